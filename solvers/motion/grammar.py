"""The motion-law grammar: text -> syntax tree -> CasADi ``SX`` expression of the shared ``t``.

Why this is safe for untrusted input
------------------------------------
The text is never run as Python. It is parsed with :func:`ast.parse` (``mode="eval"``) and the
syntax tree is walked against an allow-list; each allowed node is translated to the matching
CasADi operation and anything else is rejected with a :class:`MotionLawError`:

* number literals (``int``/``float``; not ``bool``, not complex), ``|c| <= MAX_CONSTANT``;
* the names ``t`` and ``pi``;
* unary ``+``/``-`` and binary ``+ - * / **`` (parentheses are free);
* calls by plain name of ``sin cos tan exp log sqrt abs`` (one argument), ``atan2`` (two) and
  ``min max`` (two or more); no keyword arguments, no ``*`` unpacking.

The exponent of ``**`` must be a constant expression (numbers, ``pi``, unary signs and
``+ - * / **`` of those), folded with plain float arithmetic, each intermediate bounded by
``MAX_CONSTANT`` and the result by ``MAX_EXPONENT``; so ``9**9**9`` or ``2**1000`` cost nothing.

Resource bounds are checked before any expression is built: the length of the text (before
parsing), the number of syntax nodes and their nesting depth (with an iterative walk, so a
deep tree cannot exhaust the Python stack). Errors of Python's own parser on hostile input
(``SyntaxError``, ``RecursionError``, ``MemoryError``, ``ValueError``) are turned into
:class:`MotionLawError` as well. Only printable ASCII (plus tab and line breaks, which count as
spaces) is accepted: that keeps columns in messages exact and rules out look-alike Unicode
identifiers that Python would silently normalise to ``t`` or ``sin``.
"""

from __future__ import annotations

import ast
import math
import re
from collections.abc import Callable, Mapping
from typing import Any

import casadi as ca

from solvers.motion.errors import MotionLawError
from solvers.motion.symbol import T_SYMBOL

#: Longest accepted motion-law text, in characters (checked before parsing).
MAX_SOURCE_LENGTH = 500
#: Most syntax nodes (numbers, names, operations, calls, arguments) in one law.
MAX_NODES = 200
#: Deepest nesting of syntax nodes: ``-(-(t))`` and ``sin(cos(t))`` have depth 3. Parentheses
#: alone do not count, and a chain ``a + b - c + ...`` or ``a * b / c ...`` is one level.
MAX_DEPTH = 32
#: Largest magnitude of a number literal, and of every folded constant in an exponent.
MAX_CONSTANT = 1e6
#: Largest magnitude of the (constant) exponent of ``**``.
MAX_EXPONENT = 10.0


_UNARY_FUNCTIONS: dict[str, Callable[[Any], Any]] = {
    "sin": ca.sin,
    "cos": ca.cos,
    "tan": ca.tan,
    "exp": ca.exp,
    "log": ca.log,
    "sqrt": ca.sqrt,
    "abs": ca.fabs,
}
_FUNCTION_NAMES = (*_UNARY_FUNCTIONS, "atan2", "min", "max")
#: The variables of a motion law: time only. A water current's fields add x and y
#: (:mod:`solvers.model.current`).
LAW_VARIABLES: Mapping[str, ca.SX] = {"t": T_SYMBOL}


def _hint(variables: Mapping[str, ca.SX]) -> str:
    """What a text may use, for messages: "use t, pi, numbers and sin cos ..." for a law."""
    return "use " + ", ".join(variables) + ", pi, numbers and " + " ".join(_FUNCTION_NAMES)


# Syntax the grammar does not have, described for error messages.
_DESCRIPTIONS: dict[type[ast.AST], str] = {
    ast.Attribute: "attribute access",
    ast.Subscript: "indexing",
    ast.Slice: "slicing",
    ast.Compare: "a comparison",
    ast.BoolOp: "a boolean operator",
    ast.IfExp: "a conditional expression",
    ast.Lambda: "a lambda",
    ast.NamedExpr: "an assignment expression",
    ast.JoinedStr: "an f-string",
    ast.FormattedValue: "an f-string",
    ast.List: "a list",
    ast.Tuple: "a tuple",
    ast.Set: "a set",
    ast.Dict: "a dict",
    ast.ListComp: "a comprehension",
    ast.SetComp: "a comprehension",
    ast.DictComp: "a comprehension",
    ast.GeneratorExp: "a generator expression",
    ast.Starred: "* unpacking",
    ast.Await: "await",
    ast.Yield: "yield",
    ast.YieldFrom: "yield",
    ast.Call: "a call",
}
_BINARY_SYMBOLS: dict[type[ast.operator], str] = {
    ast.Add: "+",
    ast.Sub: "-",
    ast.Mult: "*",
    ast.Div: "/",
    ast.Pow: "**",
    ast.Mod: "%",
    ast.FloorDiv: "//",
    ast.MatMult: "@",
    ast.LShift: "<<",
    ast.RShift: ">>",
    ast.BitOr: "|",
    ast.BitXor: "^",
    ast.BitAnd: "&",
}
_BINARY_ALLOWED = (ast.Add, ast.Sub, ast.Mult, ast.Div, ast.Pow)
_PRECEDENCE: dict[type[ast.operator], int] = {ast.Add: 1, ast.Sub: 1, ast.Mult: 2, ast.Div: 2}
# Tokens that carry no syntax-node weight: operators and load/store contexts.
_UNCOUNTED = (ast.expr_context, ast.operator, ast.unaryop, ast.boolop, ast.cmpop)


_FORBIDDEN_CHARACTER = re.compile(r"[^\x20-\x7e\t\n\r]|#")


def to_sx(text: str, variables: Mapping[str, ca.SX] = LAW_VARIABLES) -> ca.SX:
    """Translate a motion-law text to CasADi, after every check of the grammar and its bounds.

    Parameters
    ----------
    text : str
        An expression in t such as ``"11 - 2.1*t"`` (the grammar is the module docstring's).
    variables : the names the text may use and their symbols (``t`` alone for a motion law;
        a current's field also has ``x`` and ``y``).

    Returns
    -------
    ca.SX, shape (1, 1)
        The law as an expression of :data:`T_SYMBOL` (a constant if it does not use ``t``).

    Raises
    ------
    MotionLawError
        The text is not in the grammar or exceeds a bound (``MAX_SOURCE_LENGTH``,
        ``MAX_NODES``, ``MAX_DEPTH``, ``MAX_CONSTANT``, ``MAX_EXPONENT``); ``column`` says where.
    """
    body, offset = _parse(text)
    _check_size(body, offset)
    return _Compiler(text, offset, variables).expr(body)


def check_magnitude(value: float, shown: str, column: int | None, kind: str = "number") -> None:
    """Reject a number literal or folded constant that is not finite or too large."""
    where = "" if column is None else f" at column {column}"
    if not math.isfinite(value):
        raise MotionLawError(f"{kind} {shown}{where} is not finite", column)
    if abs(value) > MAX_CONSTANT:
        raise MotionLawError(
            f"{kind} {shown}{where} is too large; numbers and constants must satisfy "
            f"|c| <= {MAX_CONSTANT:g}",
            column,
        )


def _parse(text: str) -> tuple[ast.expr, int]:
    """Parse the law after the checks that must come first.

    Returns
    -------
    body : ast.expr
        The expression's syntax tree.
    offset : int
        Characters of leading whitespace stripped before parsing (for columns).
    """
    if len(text) > MAX_SOURCE_LENGTH:
        raise MotionLawError(
            f"motion law is {len(text)} characters long; at most {MAX_SOURCE_LENGTH} are allowed"
        )
    bad = _FORBIDDEN_CHARACTER.search(text)
    if bad is not None:
        column = bad.start() + 1
        char = bad.group()
        if char == "\x00":
            raise MotionLawError(f"null byte at column {column} is not allowed", column)
        if char == "#":
            raise MotionLawError(f"comments ('#') are not allowed (column {column})", column)
        raise MotionLawError(
            f"character {char!r} (U+{ord(char):04X}) at column {column} is not allowed; "
            "motion laws are plain ASCII",
            column,
        )
    # Line breaks are plain white space here; one character for one keeps columns exact.
    flat = text.replace("\r", " ").replace("\n", " ")
    stripped = flat.lstrip(" \t")
    if not stripped.strip():
        raise MotionLawError("motion law is empty; give an expression in t or a number")
    offset = len(flat) - len(stripped)
    try:
        tree = ast.parse(stripped, mode="eval")
    except SyntaxError as exc:
        at: int | None = None
        if isinstance(exc.offset, int) and exc.offset > 0:
            at = exc.offset + offset
        where = "" if at is None else f" at column {at}"
        hint = " (incomplete expression?)" if exc.offset == 0 else ""
        raise MotionLawError(f"syntax error{where}: {exc.msg}{hint}", at) from None
    except (RecursionError, MemoryError):
        raise MotionLawError("motion law is too deeply nested to parse") from None
    except ValueError as exc:
        raise MotionLawError(f"motion law cannot be parsed: {exc}") from None
    return tree.body, offset


def _column(node: ast.AST, offset: int) -> int | None:
    col = getattr(node, "col_offset", None)
    return None if col is None else col + 1 + offset


def _check_size(body: ast.expr, offset: int) -> None:
    """Bound the number of syntax nodes and their nesting depth (iteratively)."""
    stack: list[tuple[ast.AST, int]] = [(body, 1)]
    count = 0
    while stack:
        node, depth = stack.pop()
        count += 1
        if count > MAX_NODES:
            raise MotionLawError(
                f"motion law is too complex: more than {MAX_NODES} numbers, names and operations"
            )
        if depth > MAX_DEPTH:
            column = _column(node, offset)
            where = "" if column is None else f" (at column {column})"
            raise MotionLawError(
                f"motion law is nested too deeply{where}: at most {MAX_DEPTH} levels are allowed",
                column,
            )
        for child in ast.iter_child_nodes(node):
            if not isinstance(child, _UNCOUNTED):
                stack.append((child, depth + (0 if _continues_chain(node, child) else 1)))


def _continues_chain(parent: ast.AST, child: ast.AST) -> bool:
    """Whether child is the left operand of parent and of the same precedence (``a + b - c``).

    Such chains are flat to a reader; they count as one nesting level, so a long sum is bounded
    by ``MAX_NODES`` rather than ``MAX_DEPTH`` (compilation recursion stays <= ``MAX_NODES``).
    """
    if not (isinstance(parent, ast.BinOp) and isinstance(child, ast.BinOp)):
        return False
    level = _PRECEDENCE.get(type(parent.op))
    return child is parent.left and level is not None and level == _PRECEDENCE.get(type(child.op))


def _describe(node: ast.AST) -> str:
    if isinstance(node, ast.Constant):
        value = node.value
        if isinstance(value, bool):
            return f"the boolean {value}"
        if isinstance(value, complex):
            return "a complex number"
        if isinstance(value, str):
            return "a string"
        if isinstance(value, bytes):
            return "a bytes literal"
        return repr(value)
    if isinstance(node, ast.UnaryOp):
        return "the operator 'not'" if isinstance(node.op, ast.Not) else "the operator '~'"
    return _DESCRIPTIONS.get(type(node), f"syntax {type(node).__name__!r}")


class _Compiler:
    """Translates an allow-listed syntax tree to CasADi (trees are already size-checked)."""

    def __init__(self, text: str, offset: int, variables: Mapping[str, ca.SX]) -> None:
        self.text = text
        self.offset = offset
        self.variables = variables
        self.hint = _hint(variables)

    def column(self, node: ast.AST) -> int | None:
        return _column(node, self.offset)

    def where(self, node: ast.AST) -> str:
        column = self.column(node)
        return "" if column is None else f" at column {column}"

    def segment(self, node: ast.AST) -> str:
        start = getattr(node, "col_offset", None)
        end = getattr(node, "end_col_offset", None)
        if start is None or end is None:
            return "?"
        piece = self.text[start + self.offset : end + self.offset]
        return piece if len(piece) <= 40 else piece[:37] + "..."

    def fail(self, message: str, node: ast.AST) -> MotionLawError:
        return MotionLawError(message, self.column(node))

    def not_allowed(self, node: ast.AST) -> MotionLawError:
        return self.fail(f"{_describe(node)} is not allowed{self.where(node)}; {self.hint}", node)

    def operator_column(self, node: ast.BinOp) -> int | None:
        """Column of the operator symbol: first non-blank, non-')' after the left operand."""
        end = node.left.end_col_offset
        if end is None:
            return self.column(node)
        i = end + self.offset
        while i < len(self.text) and self.text[i] in " \t\r\n)":
            i += 1
        return i + 1

    # ---------------------------------------------------------------- expressions in t

    def expr(self, node: ast.expr) -> ca.SX:
        if isinstance(node, ast.Constant):
            return ca.SX(self.number(node))
        if isinstance(node, ast.Name):
            return self.name(node)
        if isinstance(node, ast.UnaryOp):
            if isinstance(node.op, ast.UAdd):
                return self.expr(node.operand)
            if isinstance(node.op, ast.USub):
                return -self.expr(node.operand)
            raise self.not_allowed(node)
        if isinstance(node, ast.BinOp):
            return self.binary(node)
        if isinstance(node, ast.Call):
            return self.call(node)
        raise self.not_allowed(node)

    def number(self, node: ast.Constant) -> float:
        value = node.value
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.not_allowed(node)
        column = self.column(node)
        check_magnitude(value, self.segment(node), column)
        return float(value)

    def name(self, node: ast.Name) -> ca.SX:
        if node.id in self.variables:
            return self.variables[node.id]
        if node.id == "pi":
            return ca.SX(math.pi)
        if node.id in _FUNCTION_NAMES:
            raise self.fail(
                f"function {node.id!r}{self.where(node)} must be called, e.g. {node.id}(t)", node
            )
        raise self.fail(f"name {node.id!r} is not allowed{self.where(node)}; {self.hint}", node)

    def binary(self, node: ast.BinOp) -> ca.SX:
        if not isinstance(node.op, _BINARY_ALLOWED):
            column = self.operator_column(node)
            symbol = _BINARY_SYMBOLS.get(type(node.op), type(node.op).__name__)
            raise MotionLawError(
                f"operator {symbol!r} at column {column} is not allowed; "
                "use + - * / and ** (with a constant exponent)",
                column,
            )
        if isinstance(node.op, ast.Pow):
            base = self.expr(node.left)
            exponent = self.exponent(node.right)
            return base ** (int(exponent) if exponent.is_integer() else exponent)
        left = self.expr(node.left)
        right = self.expr(node.right)
        if isinstance(node.op, ast.Add):
            return left + right
        if isinstance(node.op, ast.Sub):
            return left - right
        if isinstance(node.op, ast.Mult):
            return left * right
        return left / right

    def call(self, node: ast.Call) -> ca.SX:
        func = node.func
        if not isinstance(func, ast.Name):
            what = "the result of a call" if isinstance(func, ast.Call) else _describe(func)
            raise self.fail(
                f"{what}{self.where(func)} cannot be called; only the functions "
                f"{' '.join(_FUNCTION_NAMES)} can be called, by plain name",
                func,
            )
        name = func.id
        if name not in _FUNCTION_NAMES:
            if name in self.variables or name == "pi":
                raise self.fail(
                    f"{name!r}{self.where(func)} is not a function; write {name}*(...) "
                    "for a product",
                    func,
                )
            raise self.fail(
                f"function {name!r} is not allowed{self.where(func)}; {self.hint}", func
            )
        if node.keywords:
            keyword = node.keywords[0]
            raise self.fail(
                f"keyword arguments are not allowed{self.where(keyword)}: write {name}(t), "
                f"not {name}(x=t)",
                keyword,
            )
        for arg in node.args:
            if isinstance(arg, ast.Starred):
                raise self.fail(f"* unpacking is not allowed{self.where(arg)}", arg)
        n = len(node.args)
        if name in _UNARY_FUNCTIONS:
            if n != 1:
                raise self.fail(
                    f"{name}(){self.where(func)} takes exactly 1 argument, got {n}", func
                )
            return _UNARY_FUNCTIONS[name](self.expr(node.args[0]))
        if name == "atan2":
            if n != 2:
                raise self.fail(
                    f"atan2(){self.where(func)} takes exactly 2 arguments (y, x), got {n}", func
                )
            return ca.atan2(self.expr(node.args[0]), self.expr(node.args[1]))
        if n < 2:
            raise self.fail(f"{name}(){self.where(func)} takes at least 2 arguments, got {n}", func)
        combine = ca.fmin if name == "min" else ca.fmax
        result = self.expr(node.args[0])
        for arg in node.args[1:]:
            result = combine(result, self.expr(arg))
        return result

    # ---------------------------------------------------------------- constant exponents

    def exponent(self, node: ast.expr) -> float:
        value = self.fold(node)
        if abs(value) > MAX_EXPONENT:
            shown = self.segment(node)
            shown += "" if shown == f"{value:g}" else f" = {value:.6g}"
            raise self.fail(
                f"exponent {shown}{self.where(node)} is too large; "
                f"exponents must satisfy |p| <= {MAX_EXPONENT:g}",
                node,
            )
        return value

    def fold(self, node: ast.expr) -> float:
        """Value of a constant expression with float arithmetic, every step bounded."""
        if isinstance(node, ast.Constant):
            return self.number(node)
        if isinstance(node, ast.Name):
            if node.id == "pi":
                return math.pi
            if node.id in self.variables:
                name = node.id
                raise self.fail(
                    f"{name}{self.where(node)} is not allowed in an exponent: exponents must be "
                    f"constant (for a^{name} write exp({name}*log(a)))",
                    node,
                )
            raise self.fail(f"name {node.id!r} is not allowed{self.where(node)}; {self.hint}", node)
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.UAdd | ast.USub):
            operand = self.fold(node.operand)
            return operand if isinstance(node.op, ast.UAdd) else -operand
        if isinstance(node, ast.Call):
            raise self.fail(
                f"function calls are not allowed in an exponent{self.where(node)}: exponents "
                "must be constant numbers",
                node,
            )
        if not isinstance(node, ast.BinOp):
            raise self.not_allowed(node)
        if not isinstance(node.op, _BINARY_ALLOWED):
            return float(self.binary(node))  # raises the operator error
        left = self.fold(node.left)
        right = self.exponent(node.right) if isinstance(node.op, ast.Pow) else self.fold(node.right)
        result: float | complex
        try:
            if isinstance(node.op, ast.Add):
                result = left + right
            elif isinstance(node.op, ast.Sub):
                result = left - right
            elif isinstance(node.op, ast.Mult):
                result = left * right
            elif isinstance(node.op, ast.Div):
                result = left / right
            else:
                result = left**right
        except (OverflowError, ZeroDivisionError):
            raise self.fail(
                f"constant {self.segment(node)}{self.where(node)} cannot be computed "
                "(overflow or division by zero)",
                node,
            ) from None
        if isinstance(result, complex):
            raise self.fail(
                f"constant {self.segment(node)}{self.where(node)} is not a real number", node
            )
        column = self.column(node)
        check_magnitude(result, f"{self.segment(node)} = {result:.6g}", column, "constant")
        return result
