"""Obstacle motion laws: text such as ``"8 + 2*cos(60*t)"`` compiled to CasADi expressions.

A motion law is one coordinate of an obstacle centre as a function of time ``t`` (s). Clients
send it as a string or as a plain number (a static obstacle). :func:`compile_law` turns it into a
:class:`MotionLaw` that holds a CasADi ``SX`` expression of one shared, module-level symbol
(:func:`t_symbol`), so laws of different obstacles can be combined in one NLP, differentiated
symbolically and evaluated quickly on numpy arrays.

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

Evaluation
----------
Derivatives are CasADi's (``ca.jacobian``), so they are exact, and :meth:`MotionLaw.function`
can be embedded in an NLP. :meth:`MotionLaw.evaluate` runs the CasADi instruction list of the
law (or of a derivative) with numpy ufuncs over blocks of samples: the same IEEE operations,
vectorised; anything it does not translate is evaluated by a mapped CasADi function instead.
A law pickles as serialized SX and is re-bound to the receiving process's shared symbol.
"""

from __future__ import annotations

import ast
import math
import numbers
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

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

#: The one time symbol every law is an expression of.
T_SYMBOL: ca.SX = ca.SX.sym("t")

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
_ALLOWED_HINT = "use t, pi, numbers and " + " ".join(_FUNCTION_NAMES)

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
_QUANTITIES = ("value", "first derivative (velocity)", "second derivative (acceleration)")
# Samples per call of a mapped CasADi function in MotionLaw._evaluate_casadi; a shorter tail is
# padded, or evaluated sample by sample if at most _SMALL_N long. Inputs of at most _SMALL_N
# samples always go to CasADi (cheaper than numpy's per-instruction overhead).
_CHUNK = 1024
_SMALL_N = 16
# Samples per block of the numpy evaluator (bounds its work memory to sz_w * 8 * _NP_CHUNK bytes).
_NP_CHUNK = 8192


class MotionLawError(ValueError):
    """A motion law that is not accepted.

    Attributes
    ----------
    message : str
        What is wrong and where, in words.
    column : int or None
        1-based column (character index + 1) in the law text of the offending construct, when
        known; a line break counts as one character.
    """

    def __init__(self, message: str, column: int | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.column = column

    def __str__(self) -> str:
        return self.message


def t_symbol() -> ca.SX:
    """The shared time symbol.

    Returns
    -------
    ca.SX, shape (1, 1)
        The symbol every :attr:`MotionLaw.expr` is an expression of.
    """
    return T_SYMBOL


@dataclass(frozen=True)
class MotionLaw:
    """One coordinate of an obstacle centre as a function of time.

    Build it with :func:`compile_law`. Laws compare equal (and hash) by their ``source``.

    Attributes
    ----------
    source : str
        The text as given; a number is stored as its ``repr``.
    expr : ca.SX, shape (1, 1)
        The law as an expression of :func:`t_symbol`.
    is_constant : bool
        Whether ``expr`` does not depend on t (a static coordinate).
    """

    source: str
    expr: ca.SX = field(compare=False, repr=False)
    is_constant: bool
    # Derived CasADi objects, built on first use; a plain dict so the dataclass stays frozen.
    _cache: dict[str, Any] = field(
        default_factory=dict, init=False, repr=False, compare=False, hash=False
    )

    def __post_init__(self) -> None:
        if not isinstance(self.expr, ca.SX) or self.expr.shape != (1, 1):
            raise MotionLawError("a motion law must be a scalar casadi SX expression")
        if any(not ca.is_equal(v, T_SYMBOL) for v in ca.symvar(self.expr)):
            raise MotionLawError("a motion law may only depend on the shared symbol t_symbol()")
        if self.is_constant != (not ca.depends_on(self.expr, T_SYMBOL)):
            raise MotionLawError("is_constant does not match the expression")

    def __reduce__(self) -> tuple[Callable[[str, str, bool], MotionLaw], tuple[str, str, bool]]:
        # Pickle (e.g. to a worker process) as serialized SX, re-bound on load to that process's
        # shared symbol; the default would need a CasADi pickle context and a foreign symbol.
        return _restore_law, (self.source, self.expr.serialize(), self.is_constant)

    def derivatives(self) -> tuple[ca.SX, ca.SX, ca.SX]:
        """The law and its first two time derivatives.

        Returns
        -------
        p, p_dot, p_ddot : ca.SX, shape (1, 1) each
            Expressions of :func:`t_symbol`: position, dp/dt and d2p/dt2.
        """
        if "derivatives" not in self._cache:
            # densify: the derivative of e.g. 2*t is a structural zero with no stored value,
            # which a numeric buffer evaluation would otherwise leave unwritten.
            p_dot = ca.densify(ca.jacobian(self.expr, T_SYMBOL))
            p_ddot = ca.densify(ca.jacobian(p_dot, T_SYMBOL))
            self._cache["derivatives"] = (ca.densify(self.expr), p_dot, p_ddot)
        result: tuple[ca.SX, ca.SX, ca.SX] = self._cache["derivatives"]
        return result

    def function(self) -> ca.Function:
        """A CasADi function of time giving the law and its derivatives (built once).

        Returns
        -------
        ca.Function
            ``law(t) -> (p, p_dot, p_ddot)``, input and outputs of shape (1, 1); it can be
            called on numbers or embedded in symbolic (SX/MX) expressions.
        """
        if "function" not in self._cache:
            self._cache["function"] = ca.Function(
                "law", [T_SYMBOL], list(self.derivatives()), ["t"], ["p", "p_dot", "p_ddot"]
            )
        result: ca.Function = self._cache["function"]
        return result

    def evaluate(self, times: ArrayLike, order: int = 0) -> FloatArray:
        """The law, or one of its time derivatives, at many times.

        Parameters
        ----------
        times : array_like of float, shape (n,)
            Times in s (any shape is accepted and kept).
        order : {0, 1, 2}
            0 for the value, 1 for dp/dt, 2 for d2p/dt2.

        Returns
        -------
        ndarray of float64, shape (n,)
            Values at ``times`` (same shape as ``times``). Non-finite results (e.g. a log of a
            negative number) are returned as NaN/inf, not raised; see :func:`check_finite`.
        """
        if isinstance(order, bool) or order not in (0, 1, 2):
            raise ValueError(f"order must be 0, 1 or 2, got {order!r}")
        t = np.asarray(times, dtype=np.float64)
        flat = np.ascontiguousarray(t.reshape(-1))
        if self.is_constant:
            value = self._constant_value() if order == 0 else 0.0
            return np.full(t.shape, value, dtype=np.float64)
        program = self._program(order)
        if flat.size <= _SMALL_N or program is None:
            return self._evaluate_casadi(flat, order).reshape(t.shape)
        return _run_program(program, flat).reshape(t.shape)

    def _evaluate_casadi(self, flat: FloatArray, order: int) -> FloatArray:
        """CasADi's own evaluation: shape (n,) -> (n,), in chunks of a mapped function."""
        n = flat.size
        out = np.empty(n, dtype=np.float64)
        full = n - n % _CHUNK
        if full:
            buf, run = self._mapped_function(order).buffer()
            for s in range(0, full, _CHUNK):
                _bind(buf, flat[s : s + _CHUNK], out[s : s + _CHUNK])
                run()
        tail = n - full
        if 0 < tail <= _SMALL_N:
            buf, run = self._scalar_function(order).buffer()
            for i in range(full, n):
                _bind(buf, flat[i : i + 1], out[i : i + 1])
                run()
        elif tail:
            padded_in = np.full(_CHUNK, flat[-1])
            padded_in[:tail] = flat[full:]
            padded_out = np.empty(_CHUNK, dtype=np.float64)
            buf, run = self._mapped_function(order).buffer()
            _bind(buf, padded_in, padded_out)
            run()
            out[full:] = padded_out[:tail]
        return out

    def _program(self, order: int) -> _Program | None:
        """The instruction list of :meth:`_scalar_function` for numpy, or None if unsupported."""
        key = f"program{order}"
        if key not in self._cache:
            self._cache[key] = _numpy_program(self._scalar_function(order))
        result: _Program | None = self._cache[key]
        return result

    def _scalar_function(self, order: int) -> ca.Function:
        """``f(t) -> d^order p / dt^order``, one output (cheaper than all three)."""
        key = f"order{order}"
        if key not in self._cache:
            self._cache[key] = ca.Function(f"law_d{order}", [T_SYMBOL], [self.derivatives()[order]])
        result: ca.Function = self._cache[key]
        return result

    def _mapped_function(self, order: int) -> ca.Function:
        """:meth:`_scalar_function` mapped over ``_CHUNK`` samples: (1, _CHUNK) -> (1, _CHUNK)."""
        key = f"map{order}"
        if key not in self._cache:
            self._cache[key] = self._scalar_function(order).map(_CHUNK)
        result: ca.Function = self._cache[key]
        return result

    def _constant_value(self) -> float:
        if "constant" not in self._cache:
            self._cache["constant"] = float(ca.evalf(self.expr))
        result: float = self._cache["constant"]
        return result


def _restore_law(source: str, serialized: str, is_constant: bool) -> MotionLaw:
    """Unpickle a :class:`MotionLaw`, re-binding its time symbol to :data:`T_SYMBOL`."""
    expr = ca.SX.deserialize(serialized)
    symbols = ca.symvar(expr)
    if symbols:
        expr = ca.substitute(expr, ca.vertcat(*symbols), ca.SX.ones(len(symbols)) * T_SYMBOL)
    return MotionLaw(source, expr, is_constant)


def _bind(buf: ca.FunctionBuffer, arg: FloatArray, res: FloatArray) -> None:
    """Point a CasADi function buffer at contiguous float64 input and output arrays (no copy)."""
    # casadi's stub lists a byte-size argument that the SWIG wrapper takes from the buffer.
    buf.set_arg(0, arg.data)  # type: ignore[call-arg]
    buf.set_res(0, res.data)  # type: ignore[call-arg]


# ------------------------------------------------------------- numpy evaluation of SX code
#
# CasADi evaluates a mapped function one sample at a time; running its instruction list with
# numpy ufuncs on blocks of samples gives the same IEEE operations, vectorised (several times
# faster for transcendental-heavy laws). Only the opcodes below are translated; a function that
# uses any other opcode is evaluated by CasADi itself.

_K_INPUT, _K_OUTPUT, _K_CONST, _K_UNARY, _K_BINARY, _K_IF_ELSE_ZERO = range(6)
# (kind, ufunc, output slot, first input slot, second input slot, constant)
_Step = tuple[int, Callable[..., Any], int, int, int, float]
# (work slots, steps)
_Program = tuple[int, tuple[_Step, ...]]


def _twice(x: FloatArray, out: FloatArray) -> FloatArray:
    return np.multiply(x, 2.0, out=out)


_NP_UNARY: dict[int, Callable[..., Any]] = {
    ca.OP_NEG: np.negative,
    ca.OP_TWICE: _twice,
    ca.OP_SQ: np.square,
    ca.OP_INV: np.reciprocal,
    ca.OP_SQRT: np.sqrt,
    ca.OP_SIN: np.sin,
    ca.OP_COS: np.cos,
    ca.OP_TAN: np.tan,
    ca.OP_EXP: np.exp,
    ca.OP_LOG: np.log,
    ca.OP_FABS: np.fabs,
    ca.OP_SIGN: np.sign,
    ca.OP_NOT: np.logical_not,
}


def _fmin(x: Any, y: Any, out: Any) -> Any:
    """CasADi's fmin, signed zeros included: of +0 and -0 it keeps the first (numpy's fmin
    may return -0, and atan2 then lands on the other side of its branch cut)."""
    out[...] = np.where((x == 0) & (y == 0), x, np.fmin(x, y))
    return out


def _fmax(x: Any, y: Any, out: Any) -> Any:
    """CasADi's fmax, signed zeros as in :func:`_fmin`."""
    out[...] = np.where((x == 0) & (y == 0), x, np.fmax(x, y))
    return out


_NP_BINARY: dict[int, Callable[..., Any]] = {
    ca.OP_ADD: np.add,
    ca.OP_SUB: np.subtract,
    ca.OP_MUL: np.multiply,
    ca.OP_DIV: np.divide,
    ca.OP_POW: np.power,
    ca.OP_CONSTPOW: np.power,
    ca.OP_ATAN2: np.arctan2,
    ca.OP_FMIN: _fmin,
    ca.OP_FMAX: _fmax,
    ca.OP_LT: np.less,
    ca.OP_LE: np.less_equal,
    ca.OP_EQ: np.equal,
    ca.OP_NE: np.not_equal,
    ca.OP_AND: np.logical_and,
    ca.OP_OR: np.logical_or,
}


def _numpy_program(f: ca.Function) -> _Program | None:
    """Translate a scalar SX function ``t -> y`` to numpy steps; None if it cannot be."""
    size = int(f.sz_w())
    steps: list[_Step] = []
    unused = np.positive
    for k in range(f.n_instructions()):
        op = f.instruction_id(k)
        ins = [int(i) for i in f.instruction_input(k)]
        outs = [int(i) for i in f.instruction_output(k)]
        # For OP_INPUT ``ins`` is (input, nonzero) and for OP_OUTPUT ``outs`` is (output,
        # nonzero); both are 0 for a scalar function. Everything else is a work-vector slot.
        step: _Step
        if op == ca.OP_INPUT:
            step, slots = (_K_INPUT, unused, outs[0], 0, 0, 0.0), outs[:1]
        elif op == ca.OP_OUTPUT:
            step, slots = (_K_OUTPUT, unused, 0, ins[0], 0, 0.0), ins[:1]
        elif op == ca.OP_CONST:
            value = float(f.instruction_constant(k))
            step, slots = (_K_CONST, unused, outs[0], 0, 0, value), outs[:1]
        elif op in _NP_UNARY:
            step, slots = (_K_UNARY, _NP_UNARY[op], outs[0], ins[0], 0, 0.0), outs[:1] + ins[:1]
        elif op in _NP_BINARY or op == ca.OP_IF_ELSE_ZERO:
            kind = _K_IF_ELSE_ZERO if op == ca.OP_IF_ELSE_ZERO else _K_BINARY
            fn = _NP_BINARY.get(op, unused)
            step, slots = (kind, fn, outs[0], ins[0], ins[1], 0.0), outs[:1] + ins[:2]
        else:
            return None
        if any(not 0 <= i < size for i in slots):
            return None
        steps.append(step)
    if sum(step[0] == _K_OUTPUT for step in steps) != 1:
        return None
    return size, tuple(steps)


def _run_program(program: _Program, flat: FloatArray) -> FloatArray:
    """Run numpy steps on times of shape (n,); returns shape (n,)."""
    size, steps = program
    n = flat.size
    out = np.empty(n, dtype=np.float64)
    work = np.empty((max(size, 1), min(n, _NP_CHUNK)), dtype=np.float64)
    with np.errstate(all="ignore"):
        for s in range(0, n, _NP_CHUNK):
            e = min(n, s + _NP_CHUNK)
            w = work[:, : e - s]
            for kind, fn, o, a, b, c in steps:
                if kind == _K_BINARY:
                    fn(w[a], w[b], out=w[o])
                elif kind == _K_UNARY:
                    fn(w[a], out=w[o])
                elif kind == _K_CONST:
                    w[o].fill(c)
                elif kind == _K_INPUT:
                    w[o] = flat[s:e]
                elif kind == _K_OUTPUT:
                    out[s:e] = w[a]
                else:
                    w[o] = np.where(w[a] != 0, w[b], 0.0)
    return out


def compile_law(source: str | float | int) -> MotionLaw:
    """Compile a motion law given as text or as a number.

    Parameters
    ----------
    source : str or float or int
        An expression in t such as ``"11 - 2.1*t"`` (grammar in the module docstring), or a
        finite number with ``|c| <= MAX_CONSTANT`` for a static coordinate (not a ``bool``).

    Returns
    -------
    MotionLaw
        The law; ``expr`` is a (1, 1) ``SX`` expression of :func:`t_symbol`.

    Raises
    ------
    MotionLawError
        The input is not in the grammar, exceeds a bound (``MAX_SOURCE_LENGTH``,
        ``MAX_NODES``, ``MAX_DEPTH``, ``MAX_CONSTANT``, ``MAX_EXPONENT``) or is a constant
        expression that is not finite (e.g. ``"log(0)"``).
    """
    if isinstance(source, bool | np.bool_):
        raise MotionLawError(f"a motion law must be a string or a number, not the boolean {source}")
    if isinstance(source, numbers.Integral):
        integer = int(source)
        _check_magnitude(integer, repr(integer), None)
        return MotionLaw(repr(integer), ca.SX(float(integer)), True)
    if isinstance(source, numbers.Real):
        number = float(source)
        _check_magnitude(number, repr(number), None)
        return MotionLaw(repr(number), ca.SX(number), True)
    if not isinstance(source, str):
        raise MotionLawError(
            f"a motion law must be a string or a number, not {type(source).__name__}"
        )
    return _compile_text(str(source))


@lru_cache(maxsize=1024)
def _compile_text(text: str) -> MotionLaw:
    """The text path of :func:`compile_law`, once per distinct text in a process: a request
    is validated, checked and planned with the same compiled law (and its evaluation
    programs), and the next request with the same laws starts from them. A law is immutable
    apart from its caches, so sharing it is safe; rejections are not cached."""
    body, offset = _parse(text)
    _check_size(body, offset)
    expr = _Compiler(text, offset).expr(body)
    is_constant = not ca.depends_on(expr, T_SYMBOL)
    law = MotionLaw(text, expr, is_constant)
    if is_constant:
        value = law._constant_value()
        if not math.isfinite(value):
            raise MotionLawError(
                f"motion law {_excerpt(text)} is a constant that evaluates to {value}; "
                "it must be a finite number"
            )
    return law


def check_finite(law: MotionLaw, horizon: float, samples: int = 2001) -> None:
    """Check that a law and its first two derivatives are finite on ``[0, horizon]``.

    The check is on a uniform sample of the interval, so a singularity between two samples
    (e.g. ``1/(t - 1.2345)``) can be missed.

    Parameters
    ----------
    law : MotionLaw
        The law to check.
    horizon : float
        End of the time interval, s (finite, >= 0).
    samples : int
        Number of uniformly spaced sample times, including both ends (>= 2).

    Raises
    ------
    MotionLawError
        The value, dp/dt or d2p/dt2 is NaN or infinite at a sample; the message names the
        quantity, the first such time and a likely cause.
    ValueError
        ``horizon`` or ``samples`` is invalid.
    """
    if not (math.isfinite(horizon) and horizon >= 0):
        raise ValueError(f"horizon must be finite and >= 0, got {horizon}")
    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 2:
        raise ValueError(f"samples must be an integer >= 2, got {samples!r}")
    times = np.linspace(0.0, float(horizon), samples)
    for order in (0, 1, 2):
        values = law.evaluate(times, order)
        bad = ~np.isfinite(values)
        if bad.any():
            i = int(np.argmax(bad))
            what = _QUANTITIES[order]
            hint = _non_finite_hint(law.source, order, bool(np.isnan(values[i])))
            message = (
                f"the {what} of motion law {_excerpt(law.source)} is not finite at "
                f"t = {times[i]:.6g} s ({hint}?)"
            )
            if order:
                message += "; obstacle velocity and acceleration must be finite"
            raise MotionLawError(message)


# --------------------------------------------------------------------------- implementation

_FORBIDDEN_CHARACTER = re.compile(r"[^\x20-\x7e\t\n\r]|#")
_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


def _excerpt(text: str, limit: int = 60) -> str:
    """``repr`` of the text, shortened for messages."""
    return repr(text if len(text) <= limit else text[: limit - 3] + "...")


def _check_magnitude(value: float, shown: str, column: int | None, kind: str = "number") -> None:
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

    def __init__(self, text: str, offset: int) -> None:
        self.text = text
        self.offset = offset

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
        return self.fail(
            f"{_describe(node)} is not allowed{self.where(node)}; {_ALLOWED_HINT}", node
        )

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
        _check_magnitude(value, self.segment(node), column)
        return float(value)

    def name(self, node: ast.Name) -> ca.SX:
        if node.id == "t":
            return T_SYMBOL
        if node.id == "pi":
            return ca.SX(math.pi)
        if node.id in _FUNCTION_NAMES:
            raise self.fail(
                f"function {node.id!r}{self.where(node)} must be called, e.g. {node.id}(t)", node
            )
        raise self.fail(f"name {node.id!r} is not allowed{self.where(node)}; {_ALLOWED_HINT}", node)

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
            if name in ("t", "pi"):
                raise self.fail(
                    f"{name!r}{self.where(func)} is not a function; write {name}*(...) "
                    "for a product",
                    func,
                )
            raise self.fail(
                f"function {name!r} is not allowed{self.where(func)}; {_ALLOWED_HINT}", func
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
            if node.id == "t":
                raise self.fail(
                    f"t{self.where(node)} is not allowed in an exponent: exponents must be "
                    "constant (for a^t write exp(t*log(a)))",
                    node,
                )
            raise self.fail(
                f"name {node.id!r} is not allowed{self.where(node)}; {_ALLOWED_HINT}", node
            )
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
        _check_magnitude(result, f"{self.segment(node)} = {result:.6g}", column, "constant")
        return result


def _non_finite_hint(source: str, order: int, is_nan: bool) -> str:
    """A likely cause of a non-finite sample, from what the law uses."""
    names = set(_IDENTIFIER.findall(source))
    power = "**" in source
    division = "/" in source
    causes: list[str] = []
    if order == 0 and is_nan:
        causes += ["log of a negative number"] if "log" in names else []
        causes += ["sqrt of a negative number"] if "sqrt" in names else []
        causes += ["a fractional power of a negative number"] if power else []
        causes = causes or ["an operation on an overflowed value"]
    elif order == 0:
        causes += ["log of zero"] if "log" in names else []
        causes += ["division by zero"] if division else []
        causes += ["a negative power of zero"] if power else []
        causes += ["tan at an odd multiple of pi/2"] if "tan" in names else []
        causes += ["overflow of exp"] if "exp" in names else []
        causes = causes or ["overflow"]
    else:
        causes += ["sqrt has an infinite slope at 0"] if "sqrt" in names else []
        causes += ["a fractional power has an infinite slope at 0"] if power else []
        causes += ["log near zero"] if "log" in names else []
        causes += ["division by zero"] if division else []
        causes += ["atan2 at (0, 0)"] if "atan2" in names else []
        causes += ["overflow of exp"] if "exp" in names else []
        causes = causes or ["overflow"]
    return " or ".join(causes)


__all__: Sequence[str] = (
    "MAX_CONSTANT",
    "MAX_DEPTH",
    "MAX_EXPONENT",
    "MAX_NODES",
    "MAX_SOURCE_LENGTH",
    "T_SYMBOL",
    "MotionLaw",
    "MotionLawError",
    "check_finite",
    "compile_law",
    "t_symbol",
)
