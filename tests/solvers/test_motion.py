"""Tests for :mod:`solvers.motion`: compiling motion laws safely, evaluating them, checking them.

The property tests build random expression trees as data (nested tuples), render each tree to a
law string and compare the compiled law with a reference computed by walking the same tree with
the ``math`` module; the string itself is never run as Python.
"""

from __future__ import annotations

import copy
import math
import pickle
import time
from collections.abc import Callable
from typing import Any

import casadi as ca
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from solvers.motion import (
    MAX_CONSTANT,
    MAX_DEPTH,
    MAX_EXPONENT,
    MAX_NODES,
    MAX_SOURCE_LENGTH,
    MotionLaw,
    MotionLawError,
    check_law,
    compile_law,
    numeric,
    t_symbol,
)

Tree = tuple[Any, ...]

# ----------------------------------------------------------------------------- tree strategies

_BINARY = {"add": "+", "sub": "-", "mul": "*", "div": "/"}


def _num(c: float) -> Tree:
    return ("num", c)


def _constants(bound: float) -> st.SearchStrategy[Tree]:
    return st.one_of(
        st.integers(-int(bound), int(bound)).map(float),
        st.floats(-bound, bound, allow_nan=False).map(lambda c: round(c, 3)),
    ).map(_num)


_SAFE_UNARY = ("neg", "sin", "cos", "tan", "exp", "log", "sqrt", "abs")
_SAFE_OPS = (*_SAFE_UNARY, "add", "sub", "mul", "div", "pow", "atan2", "min", "max")
_KINKS = ("abs", "min", "max")


@st.composite
def trees(draw: st.DrawFn, kind: str, depth: int = 5) -> Tree:
    """A random expression tree.

    kind "safe": finite for every t (log, sqrt, division and negative powers only of arguments
    >= 0.5, tan and exp only of sin/cos); "smooth": "safe" without abs/min/max kinks; "wild":
    any operation on any argument, so NaN and inf occur.
    """
    bound = 10.0 if kind == "wild" else 3.0

    def sub() -> Tree:
        return draw(trees(kind, depth - 1))

    def positive() -> Tree:
        if draw(st.booleans()):
            return ("add", _num(1.0), ("pow", sub(), 2))
        return _num(round(draw(st.floats(0.5, 3.0)), 3))

    def unit() -> Tree:
        return (draw(st.sampled_from(["sin", "cos"])), sub())

    if depth <= 0 or draw(st.integers(0, 3)) == 0:
        leaf = draw(st.sampled_from(["t", "t", "num", "pi"]))
        return draw(_constants(bound)) if leaf == "num" else (leaf,)
    ops = [op for op in _SAFE_OPS if kind != "smooth" or op not in _KINKS]
    op = draw(st.sampled_from(ops))
    if kind == "wild":
        if op == "pow":
            return ("pow", sub(), draw(st.sampled_from([-2, -1, 0, 1, 2, 3, 0.5, 1.5])))
        if op in _SAFE_UNARY:
            return (op, sub())
        if op in ("min", "max"):
            return (op, *(sub() for _ in range(draw(st.integers(2, 3)))))
        return (op, sub(), sub())
    if op in ("tan", "exp"):
        return (op, unit())
    if op in ("log", "sqrt"):
        return (op, positive())
    if op in ("neg", "sin", "cos", "abs"):
        return (op, sub())
    if op in ("div", "atan2"):
        return (op, sub(), positive())
    if op == "pow":
        if draw(st.booleans()):
            return ("pow", sub(), draw(st.integers(0, 3)))
        return ("pow", positive(), draw(st.sampled_from([-2, -1, 0.5, 1.5])))
    if op in ("min", "max"):
        return (op, *(sub() for _ in range(draw(st.integers(2, 3)))))
    return (op, sub(), sub())


SAFE_TREES = trees("safe")
SMOOTH_TREES = trees("smooth", depth=4)
WILD_TREES = trees("wild")
TIMES = st.lists(st.floats(0.0, 3.0, allow_nan=False), min_size=1, max_size=8)


def render(tree: Tree) -> str:
    """The law text for a tree, fully parenthesised."""
    op = tree[0]
    if op == "t":
        return "t"
    if op == "pi":
        return "pi"
    if op == "num":
        c = tree[1]
        return f"({c!r})" if math.copysign(1.0, c) < 0 else repr(c)
    if op == "neg":
        return f"(-{render(tree[1])})"
    if op in _BINARY:
        return f"({render(tree[1])} {_BINARY[op]} {render(tree[2])})"
    if op == "pow":
        return f"({render(tree[1])})**({tree[2]!r})"
    return f"{op}({', '.join(render(arg) for arg in tree[1:])})"


def reference(tree: Tree, t: float) -> tuple[float, float]:
    """Value of the tree at t with ``math``, and the largest magnitude met on the way.

    Raises ValueError/OverflowError/ZeroDivisionError where ``math`` does (wild trees).
    """
    op = tree[0]
    if op == "t":
        return t, abs(t)
    if op == "pi":
        return math.pi, math.pi
    if op == "num":
        return float(tree[1]), abs(tree[1])
    if op == "pow":
        base, scale = reference(tree[1], t)
        value = math.pow(base, tree[2])
        return value, max(scale, abs(value))
    results = [reference(arg, t) for arg in tree[1:]]
    args = [r[0] for r in results]
    scale = max(r[1] for r in results)
    functions: dict[str, Callable[..., float]] = {
        "neg": lambda x: -x,
        "add": lambda x, y: x + y,
        "sub": lambda x, y: x - y,
        "mul": lambda x, y: x * y,
        "div": lambda x, y: x / y,
        "sin": math.sin,
        "cos": math.cos,
        "tan": math.tan,
        "exp": math.exp,
        "log": math.log,
        "sqrt": math.sqrt,
        "abs": math.fabs,
        "atan2": math.atan2,
        "min": min,
        "max": max,
    }
    value = float(functions[op](*args))
    return value, max(scale, abs(value))


def compile_tree(tree: Tree) -> MotionLaw:
    """Compile a generated tree; trees beyond the size bounds are discarded, not failures."""
    source = render(tree)
    assume(len(source) <= MAX_SOURCE_LENGTH)
    try:
        return compile_law(source)
    except MotionLawError as exc:
        assume("too complex" not in exc.message and "nested too deeply" not in exc.message)
        raise


def finite_reference(tree: Tree, t: float) -> tuple[float, float] | None:
    try:
        value, scale = reference(tree, t)
    except (OverflowError, ValueError, ZeroDivisionError):
        return None
    if not math.isfinite(value) or scale > 1e8:
        return None
    return value, scale


# ----------------------------------------------------------------------------- property tests

PROPERTY = settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@PROPERTY
@given(tree=SAFE_TREES, times=TIMES)
def test_random_trees_match_math_reference(tree: Tree, times: list[float]) -> None:
    refs = [finite_reference(tree, t) for t in times]
    assume(all(r is not None for r in refs))
    law = compile_tree(tree)
    got = law.evaluate(np.array(times))
    assert got.shape == (len(times),)
    for t, g, r in zip(times, got, refs, strict=True):
        assert r is not None
        value, scale = r
        assert abs(g - value) <= 1e-9 * (1.0 + scale), (render(tree), t, g, value)


def _central(f: Callable[[float], float], t: float, h: float) -> float:
    return (f(t + h) - f(t - h)) / (2.0 * h)


@PROPERTY
@given(tree=SMOOTH_TREES, times=TIMES)
def test_random_trees_derivatives_match_finite_differences(tree: Tree, times: list[float]) -> None:
    def value(t: float) -> float:
        return reference(tree, t)[0]

    refs = [finite_reference(tree, t) for t in times]
    assume(all(r is not None and r[1] < 1e4 for r in refs))
    law = compile_tree(tree)
    first = law.evaluate(np.array(times), 1)
    second = law.evaluate(np.array(times), 2)

    def slope(t: float) -> float:
        return float(law.evaluate(np.array([t]), 1)[0])

    compared = 0
    for t, d1, d2 in zip(times, first, second, strict=True):
        try:
            fd, fd_half = _central(value, t, 1e-5), _central(value, t, 5e-6)
        except (OverflowError, ValueError, ZeroDivisionError):
            continue
        # Well conditioned here when two step sizes agree; then the estimate is reliable.
        if abs(fd - fd_half) > 1e-7 * (1.0 + abs(fd)):
            continue
        compared += 1
        assert abs(d1 - fd_half) <= 1e-5 * (1.0 + abs(fd_half)), (render(tree), t, d1, fd_half)
        fd2, fd2_half = _central(slope, t, 1e-5), _central(slope, t, 5e-6)
        if abs(fd2 - fd2_half) <= 1e-6 * (1.0 + abs(fd2)):
            assert abs(d2 - fd2_half) <= 1e-4 * (1.0 + abs(fd2_half)), (render(tree), t)
    assume(compared > 0)


#: Operations numpy and the C library (CasADi's) may round differently, by an ulp or so; the
#: others are IEEE operations, the same everywhere.
_LIBM_OPS = frozenset(
    {ca.OP_EXP, ca.OP_LOG, ca.OP_SIN, ca.OP_COS, ca.OP_TAN, ca.OP_POW, ca.OP_CONSTPOW, ca.OP_ATAN2}
)


def rounding_sensitivity(law: MotionLaw, order: int, t: np.ndarray) -> np.ndarray:
    """Sum over the C-library operations k of the law (or its derivative) of |dy / d delta_k|
    at times t (n,): the first-order change of the value when each of their results is off by
    a relative delta_k. Rebuilt from the law's own instruction list with every such result
    times (1 + delta_k); an ill-conditioned law (sin(exp(exp(t))) at t = 5) has a huge one."""
    walked = numeric.instructions(law.scalar_function(order))
    assert walked is not None
    size, steps = walked
    ts = ca.SX.sym("t")
    work = [ca.SX(0)] * size
    deltas: list[ca.SX] = []
    out = ca.SX(0)
    for step in steps:
        if step.op == ca.OP_INPUT:
            work[step.output] = ts
        elif step.op == ca.OP_CONST:
            work[step.output] = ca.SX(step.constant)
        elif step.op == ca.OP_OUTPUT:
            out = work[step.inputs[0]]
        else:
            args = [work[i] for i in step.inputs]
            value = ca.SX.unary(step.op, *args) if len(args) == 1 else ca.SX.binary(step.op, *args)
            if step.op in _LIBM_OPS:
                deltas.append(ca.SX.sym(f"d{len(deltas)}"))
                value = value * (1 + deltas[-1])
            work[step.output] = value
    if not deltas:
        return np.zeros(t.size)
    d = ca.vertcat(*deltas)
    grad = ca.Function("g", [ts, d], [ca.jacobian(out, d)])
    zeros = np.zeros((len(deltas), t.size))
    with np.errstate(all="ignore"):
        jac = np.asarray(grad.map(t.size)(t[None, :], zeros), dtype=float)
    return np.sum(np.abs(jac.reshape(t.size, len(deltas))), axis=1)


@PROPERTY
@given(tree=WILD_TREES, times=st.lists(st.floats(-5.0, 5.0), min_size=1, max_size=40))
def test_numpy_evaluation_matches_casadi(tree: Tree, times: list[float]) -> None:
    """The vectorised numpy path gives CasADi's numbers, NaN and inf included: to 1e-9 of the
    values' scale plus what four ulps of each C-library result can change (numpy's exp may
    differ from the C library's in the last bit, which an ill-conditioned law amplifies:
    sin(exp(exp(t))) at t = 3.5 turns one ulp of exp(t) into 0.6 rad)."""
    source = render(tree)
    assume(len(source) <= MAX_SOURCE_LENGTH)
    try:
        law = compile_law(source)
    except MotionLawError:
        assume(False)  # too large, or a constant that is not finite: covered elsewhere
        raise
    x = np.repeat(np.array(times), 1 + 50 // len(times))  # > the small-input threshold
    for order in (0, 1, 2):
        fast = law.evaluate(x, order)
        reference_values = law._evaluate_casadi(x, order)
        assert (np.isnan(fast) == np.isnan(reference_values)).all(), source
        assert (np.isposinf(fast) == np.isposinf(reference_values)).all(), source
        finite = np.isfinite(reference_values)
        if finite.any():
            scale = 1.0 + float(np.max(np.abs(reference_values[finite])))
            err = np.abs(fast[finite] - reference_values[finite])
            ulps = 4 * np.finfo(float).eps * rounding_sensitivity(law, order, x[finite])
            # where even that first-order estimate reaches 1e-3 of the scale, doubles do not
            # determine the value (and a first order no longer bounds the change): no test
            ulps = np.where(np.isfinite(ulps) & (ulps < 1e-3 * scale), ulps, np.inf)
            assert np.all(err <= 1e-9 * scale + ulps), (source, order)


# ----------------------------------------------------------------------------- known values


@pytest.mark.parametrize(
    ("source", "t", "expected"),
    [
        ("2.1*t", 2.5, 5.25),
        ("11 - 2.1*t", 2.0, 6.8),
        ("7 - 2*t**2", 1.5, 2.5),
        ("8 + 2*cos(60*t)", 0.3, 8 + 2 * math.cos(18.0)),
        ("6*sin(100*t)", 0.01, 6 * math.sin(1.0)),
        ("atan2(1, t)", 2.0, math.atan2(1.0, 2.0)),
        ("max(t, 2, 1)", 0.5, 2.0),
        ("max(t, 2, 1)", 3.0, 3.0),
        ("min(t, 3)", 2.0, 2.0),
        ("min(t, 3)", 4.0, 3.0),
        ("-t**2", 3.0, -9.0),
        ("2**-1", 7.0, 0.5),
        ("pi", 1.0, math.pi),
        ("abs(t - 2)", 0.5, 1.5),
        ("exp(-t) * log(1 + t) / sqrt(t + 1)", 1.0, math.exp(-1) * math.log(2) / math.sqrt(2)),
        ("tan(t/4)", 1.0, math.tan(0.25)),
        ("+t - -t", 1.5, 3.0),
        ("t**0.5", 4.0, 2.0),
        ("2**2**3", 0.0, 256.0),
        ("(t + 1)**-2", 1.0, 0.25),
        ("t ** (1/2)", 9.0, 3.0),
        ("  (t\n + 1)", 1.0, 2.0),
    ],
)
def test_known_values(source: str, t: float, expected: float) -> None:
    value = compile_law(source).evaluate(np.array([t]))
    assert value.shape == (1,)
    assert value[0] == pytest.approx(expected, rel=1e-12, abs=1e-12)


def test_unary_minus_binds_looser_than_power() -> None:
    times = np.linspace(-2, 2, 9)
    np.testing.assert_allclose(compile_law("-t**2").evaluate(times), -(times**2))


def test_numbers_give_constant_laws() -> None:
    law = compile_law(6)
    assert law.is_constant
    assert law.source == "6"
    np.testing.assert_array_equal(law.evaluate(np.array([0.0, 1.0, 5.0])), [6.0, 6.0, 6.0])
    np.testing.assert_array_equal(law.evaluate(np.array([0.0, 1.0]), 1), [0.0, 0.0])
    assert compile_law(2.5).source == "2.5"
    assert compile_law(np.float64(2.5)).source == "2.5"
    assert compile_law(-1e6).is_constant
    assert compile_law("pi").is_constant
    assert compile_law("3 + 0*t").is_constant
    assert not compile_law("t").is_constant


@pytest.mark.parametrize("bad", [True, False, math.nan, math.inf, -math.inf, 1e7, -1000001])
def test_bad_numbers_are_rejected(bad: float) -> None:
    with pytest.raises(MotionLawError):
        compile_law(bad)


@pytest.mark.parametrize("bad", [None, [1, 2], b"t", {"t": 1}, 1j])
def test_non_law_types_are_rejected(bad: Any) -> None:
    with pytest.raises(MotionLawError, match="string or a number"):
        compile_law(bad)


def test_derivatives_of_a_parabola() -> None:
    law = compile_law("0.5*t**2")
    p, p_dot, p_ddot = law.derivatives()
    f = ca.Function("check", [t_symbol()], [p, p_dot, p_ddot])
    for t in (-1.0, 0.0, 2.5):
        values = [float(v) for v in f(t)]
        assert values == pytest.approx([0.5 * t**2, t, 1.0])
    times = np.array([-1.0, 0.0, 2.5])
    np.testing.assert_allclose(law.evaluate(times, 1), times)
    np.testing.assert_allclose(law.evaluate(times, 2), [1.0, 1.0, 1.0])


def test_function_outputs_and_caching() -> None:
    law = compile_law("8 + 2*cos(60*t)")
    f = law.function()
    assert f is law.function()
    assert f.name_in() == ["t"]
    assert f.name_out() == ["p", "p_dot", "p_ddot"]
    p, v, a = (float(x) for x in f(0.1))
    assert p == pytest.approx(8 + 2 * math.cos(6.0))
    assert v == pytest.approx(-120 * math.sin(6.0))
    assert a == pytest.approx(-7200 * math.cos(6.0))


def test_structural_zero_derivatives_are_written() -> None:
    # d2/dt2 of a linear law is a structural zero in CasADi; it must still come out as 0.0.
    law = compile_law("2.1*t")
    for n in (1, 5, 17, 3000):
        np.testing.assert_array_equal(law.evaluate(np.linspace(0, 1, n), 2), np.zeros(n))
        np.testing.assert_array_equal(law._evaluate_casadi(np.linspace(0, 1, n), 2), np.zeros(n))


def test_laws_share_one_symbol_and_combine() -> None:
    x = compile_law("11 - 2.1*t")
    y = compile_law("6*sin(100*t)")
    assert ca.depends_on(x.expr, t_symbol())
    assert ca.depends_on(y.expr, t_symbol())
    combined = ca.Function("r2", [t_symbol()], [x.expr**2 + y.expr**2])
    t = 0.2
    assert float(combined(t)) == pytest.approx((11 - 0.42) ** 2 + (6 * math.sin(20.0)) ** 2)


@pytest.mark.parametrize("n", [0, 1, 16, 17, 1023, 1024, 1025, 8192, 8193, 20000])
def test_evaluate_lengths_and_paths_agree(n: int) -> None:
    law = compile_law("0.3*sin(3*t) + exp(-t)*atan2(t, 2) + abs(t - 1) + max(t, 0.5)**1.5")
    times = np.linspace(-1.0, 4.0, n)
    f = law.function()
    for order in (0, 1, 2):
        got = law.evaluate(times, order)
        assert got.shape == (n,)
        assert got.dtype == np.float64
        expected = np.array([float(f(t)[order]) for t in times[:: max(1, n // 50)]])
        np.testing.assert_allclose(got[:: max(1, n // 50)], expected, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(law._evaluate_casadi(times, order), got, rtol=1e-12, atol=1e-12)


def test_evaluate_keeps_shape_and_accepts_lists() -> None:
    law = compile_law("2*t")
    grid = np.arange(12.0).reshape(3, 4)
    np.testing.assert_array_equal(law.evaluate(grid), 2 * grid)
    np.testing.assert_array_equal(law.evaluate(grid[:, ::2]), 2 * grid[:, ::2])
    np.testing.assert_array_equal(law.evaluate([1.0, 2.0]), [2.0, 4.0])
    assert law.evaluate(np.array(1.5)).shape == ()
    assert compile_law(3).evaluate(grid).shape == (3, 4)


@pytest.mark.parametrize("order", [-1, 3, 1.5, True])
def test_evaluate_rejects_bad_order(order: Any) -> None:
    with pytest.raises(ValueError, match="order"):
        compile_law("t").evaluate(np.array([0.0]), order)


def test_large_evaluation_is_vectorised() -> None:
    law = compile_law("8 + 2*cos(60*t)")
    times = np.linspace(0.0, 10.0, 100_000)
    values = law.evaluate(times)
    np.testing.assert_allclose(values, 8 + 2 * np.cos(60 * times), rtol=1e-13, atol=1e-13)


def test_equality_hash_and_pickle() -> None:
    law = compile_law("8 + 2*cos(60*t)")
    assert law == compile_law("8 + 2*cos(60*t)")
    assert law != compile_law("8 + 2*cos(61*t)")
    assert len({law, compile_law("8 + 2*cos(60*t)")}) == 1
    assert compile_law(6) == compile_law("6")
    for clone in (pickle.loads(pickle.dumps(law)), copy.deepcopy(law)):
        assert clone == law
        assert ca.depends_on(clone.expr, t_symbol())
        times = np.linspace(0, 1, 50)
        for order in (0, 1, 2):
            np.testing.assert_array_equal(clone.evaluate(times, order), law.evaluate(times, order))
    assert pickle.loads(pickle.dumps(compile_law(6))).is_constant


def test_direct_construction_is_validated() -> None:
    other = ca.SX.sym("s")
    with pytest.raises(MotionLawError, match="shared symbol"):
        MotionLaw("s", other, False)
    with pytest.raises(MotionLawError, match="is_constant"):
        MotionLaw("t", t_symbol(), True)
    with pytest.raises(MotionLawError, match="scalar"):
        MotionLaw("t", ca.vertcat(t_symbol(), t_symbol()), False)
    assert MotionLaw("2*t", 2 * t_symbol(), False).evaluate(np.array([3.0]))[0] == 6.0


# ----------------------------------------------------------------------------- hostile input

HOSTILE = [
    "__import__('os').system('ls')",
    "t.__class__",
    "().__class__.__bases__",
    "open('x')",
    "exec('1')",
    "lambda: 1",
    "[1,2][0]",
    "t if t else 1",
    "t < 1",
    "t and 1",
    "x",
    "sin(t, t)",
    "sin(t=1)",
    "sin",
    "9**9**9",
    "t**t",
    "2**1000",
    "1e308*10",
    "1e7",
    "'abc'",
    "True",
    "1j",
    "(" * 300 + "t" + ")" * 300,
    "-" * 400 + "t",
    "+".join(["t"] * 300),
    "t" * 10_000,
    "a" * 1_000_000,
    "",
    "   ",
    "t\x00",
    "f'{t}'",
    "sin(*[t])",
    "(lambda: t)()",
    "abs(t)(t)",
    "t[0]",
    "t.real",
    # more of the same kind
    "(" * 199 + "-" * 40 + "t" + ")" * 199,
    "+".join(["t"] * 240),
    "sin(" * 40 + "t" + ")" * 40,
    "t**(10**10)",
    "t**(1/0)",
    "t**((-8)**(1/3))",
    "t**sin(1)",
    "t % 2",
    "t // 2",
    "t @ t",
    "t ^ 1",
    "not t",
    "~t",
    "(t := 1)",
    "[t for t in 'x']",
    "{t}",
    "(t, t)",
    "t; t",
    "t # comment",
    "\uff54",  # fullwidth t, which Python would normalise to t
    "sin(t) \u2212 1",
    "log(0)",
    "1/0",
    "sqrt(-1)",
    "1e999 - 1e999",
    "min(t)",
    "atan2(t)",
    "pi(2)",
    "t(1)",
    "yield t",
    "await t",
    "sin(**{})",
    "1_000_0000",
    "0x1000000",
    "t +",
    "t \\\n + 1",
]


@pytest.mark.parametrize("source", HOSTILE, ids=lambda s: repr(s[:40]))
def test_hostile_input_is_rejected_quickly(source: str) -> None:
    start = time.perf_counter()
    with pytest.raises(MotionLawError) as info:
        compile_law(source)
    elapsed = time.perf_counter() - start
    assert elapsed < 0.1, f"{elapsed:.3f} s"
    error = info.value
    assert isinstance(error, ValueError)
    assert error.message
    assert str(error) == error.message
    assert error.column is None or 1 <= error.column <= len(source) + 1


@pytest.mark.parametrize(
    ("source", "column", "fragment"),
    [
        ("t + x", 5, "name 'x' is not allowed at column 5"),
        ("sin(t) + open(1)", 10, "'open'"),
        ("sin(t=1)", 5, "keyword"),
        ("t % 2", 3, "'%'"),
        ("(t) // 2", 5, "'//'"),
        ("t + * 2", 5, "syntax error"),
        ("2*t**t", 6, "exponent"),
        ("t**1000", 4, "exponent"),
        ("9**9**9", 4, "9**9"),
        ("t + 1e7", 5, "too large"),
        ("  t.real", 3, "attribute"),
        ("t\x00", 2, "null byte"),
        ("t + \u00e9", 5, "ASCII"),
        ("sin(t, t)", 1, "exactly 1 argument"),
        ("-" * 40 + "t", MAX_DEPTH + 1, "nested too deeply"),
    ],
)
def test_error_messages_say_what_and_where(source: str, column: int, fragment: str) -> None:
    with pytest.raises(MotionLawError) as info:
        compile_law(source)
    assert info.value.column == column
    assert fragment in info.value.message


def test_allowed_names_are_listed_in_the_message() -> None:
    with pytest.raises(MotionLawError) as info:
        compile_law("x")
    assert "use t, pi, numbers and sin cos tan exp log sqrt abs atan2 min max" in str(info.value)


def test_bounds_are_inclusive() -> None:
    assert compile_law(repr(MAX_CONSTANT)).evaluate(np.array([0.0]))[0] == MAX_CONSTANT
    compile_law(f"t**{MAX_EXPONENT:g}")
    compile_law(f"t**-{MAX_EXPONENT:g}")
    with pytest.raises(MotionLawError):
        compile_law(f"t**{MAX_EXPONENT + 0.5:g}")
    compile_law("-" * (MAX_DEPTH - 1) + "t")
    with pytest.raises(MotionLawError, match="nested too deeply"):
        compile_law("-" * MAX_DEPTH + "t")
    half = (MAX_NODES + 1) // 2
    compile_law("+".join(["t"] * half))  # half names and half - 1 additions
    with pytest.raises(MotionLawError, match="too complex"):
        compile_law("+".join(["t"] * (half + 1)))
    compile_law("t" + " " * (MAX_SOURCE_LENGTH - 1))
    with pytest.raises(MotionLawError, match="characters long"):
        compile_law("t" + " " * MAX_SOURCE_LENGTH)


def test_long_chains_count_as_one_level() -> None:
    fourier = " + ".join(f"sin({k}*t)" for k in range(1, 34))
    assert len(fourier) <= MAX_SOURCE_LENGTH
    law = compile_law(fourier)
    expected = sum(math.sin(k * 0.7) for k in range(1, 34))
    assert law.evaluate(np.array([0.7]))[0] == pytest.approx(expected, rel=1e-12)
    compile_law("*".join(["t"] * 50) + "/" + "/".join(["2"] * 40))
    nested = "t+(" * MAX_DEPTH + "t" + ")" * MAX_DEPTH
    with pytest.raises(MotionLawError, match="nested too deeply"):
        compile_law(nested)


def test_long_law_compiles_quickly() -> None:
    terms = [f"{0.1 + i / 100:.4f}*sin({1 + i / 10:.3f}*t + {i / 7:.4f})" for i in range(16)]
    source = " + ".join(terms)
    assert 450 < len(source) <= MAX_SOURCE_LENGTH
    law = compile_law(source)
    assert law.evaluate(np.array([0.0]))[0] == pytest.approx(
        sum((0.1 + i / 100) * math.sin(i / 7) for i in range(16)), rel=1e-3
    )


# ----------------------------------------------------------------------------- check_law


def test_check_law_log_of_negative_names_the_time() -> None:
    with pytest.raises(MotionLawError, match=r"'log\(t - 5\)' is not finite at t = 0\.\d* s"):
        check_law(compile_law("log(t - 5)"), 10.0)


def test_check_law_sqrt_has_unbounded_velocity_at_zero() -> None:
    with pytest.raises(MotionLawError, match=r"unbounded velocity near t = [0-9.e-]+ s") as info:
        check_law(compile_law("sqrt(t)"), 10.0)
    assert "sqrt" in info.value.message
    check_law(compile_law("sqrt(t + 1)"), 10.0)


@pytest.mark.parametrize("where", ["5", "5.123457", "2.000000001", "7.77"])
def test_check_law_judges_a_singular_point_wherever_it_falls(where: str) -> None:
    # the same law with its cusp at a sample time or between samples: the same verdict
    with pytest.raises(MotionLawError, match="unbounded velocity near t = ") as info:
        check_law(compile_law(f"sqrt(abs(t - {where}))"), 10.0)
    t = float(info.value.message.split("near t = ")[1].split(" s")[0])
    assert t == pytest.approx(float(where), abs=1e-5)


def test_check_law_rejects_magnitudes_that_would_overflow() -> None:
    check_law(compile_law("exp(t)"), 10.0)
    with pytest.raises(MotionLawError, match=r"exp\(100\*t - 500\)' (reaches|moves at)") as info:
        check_law(compile_law("5 + exp(100*t - 500)"), 10.0)
    assert "t = 5.1" in info.value.message
    with pytest.raises(MotionLawError, match=r"reaches 1\.\d+e\+06 m at t = 1\.\d+ s"):
        check_law(compile_law("exp(14*t)"), 10.0)


def test_check_law_other_cases() -> None:
    with pytest.raises(MotionLawError, match=r"1/\(t - 2\)"):
        check_law(compile_law("1/(t - 2)"), 10.0)
    with pytest.raises(MotionLawError, match=r"may jump near t = 3\.14159"):
        check_law(compile_law("atan2(sin(t), cos(t))"), 10.0)
    accepted = (
        "2.1*t", "8 + 2*cos(60*t)", "7 - 2*t**2", "6", "abs(t - 1)", "min(t, 3)", "t**1.5",
        "5 + cos(100000*t)", "atan2(1, t - 5)", "1 + 8*min(max((t - 5)*1e6, 0), 1)",
    )  # fmt: skip
    for law in accepted:
        check_law(compile_law(law), 10.0)


@pytest.mark.parametrize("horizon", [-1.0, math.inf, 0.0])
def test_check_law_rejects_bad_horizons(horizon: float) -> None:
    with pytest.raises(ValueError):
        check_law(compile_law("t"), horizon)


def test_unsupported_opcode_falls_back_to_casadi(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delitem(numeric._NP_UNARY, ca.OP_SIN)
    law = compile_law("3*sin(2*t) + t")
    assert law._program(0) is None
    times = np.linspace(0.0, 2.0, 3001)
    np.testing.assert_allclose(law.evaluate(times), 3 * np.sin(2 * times) + times, rtol=1e-13)
    np.testing.assert_allclose(law.evaluate(times, 1), 6 * np.cos(2 * times) + 1, rtol=1e-13)


@pytest.mark.parametrize("source", ["atan2(t, min(t, -t))", "atan2(t, max(-t, t))"])
def test_signed_zero_at_a_branch_cut_matches_casadi(source: str) -> None:
    """At t = 0, min(t, -t) is a zero whose sign decides atan2's side of the branch cut: the
    vectorised path must choose as CasADi does (found by the property test)."""
    law = compile_law(source)
    scalar = float(law.function()(0.0)[0])
    np.testing.assert_array_equal(law.evaluate(np.zeros(64)), np.full(64, scalar))


_PY_OPS: dict[int, Callable[..., float]] = {
    ca.OP_ADD: lambda a, b: a + b,
    ca.OP_SUB: lambda a, b: a - b,
    ca.OP_MUL: lambda a, b: a * b,
    ca.OP_DIV: lambda a, b: a / b,
    ca.OP_NEG: lambda a: -a,
    ca.OP_SQ: lambda a: a * a,
    ca.OP_TWICE: lambda a: 2 * a,
    ca.OP_SIN: math.sin,
    ca.OP_COS: math.cos,
    ca.OP_EXP: math.exp,
    ca.OP_CONSTPOW: math.pow,
}


@pytest.mark.parametrize("order", [0, 1, 2])
def test_instructions_walk_the_scalar_function_of_a_law(order: int) -> None:
    """A plain-Python walk of :func:`numeric.instructions` reproduces the law's values."""
    law = compile_law("3*sin(2*t) + exp(-t)*t**3 - cos(t)/4")
    walked = numeric.instructions(law.scalar_function(order))
    assert walked is not None
    size, steps = walked
    assert sum(step.op == ca.OP_OUTPUT for step in steps) == 1
    for t in (0.0, 0.3, 1.7, 4.0):
        w = [math.nan] * size
        value = math.nan
        for op, out, ins, constant in steps:
            assert all(0 <= i < size for i in ins)
            if op == ca.OP_INPUT:
                w[out] = t
            elif op == ca.OP_CONST:
                w[out] = constant
            elif op == ca.OP_OUTPUT:
                value = w[ins[0]]
            else:
                w[out] = _PY_OPS[op](*(w[i] for i in ins))
        expected = float(law.evaluate(np.array([t]), order)[0])
        assert value == pytest.approx(expected, rel=1e-14, abs=1e-14)


def test_scalar_function_checks_its_order() -> None:
    law = compile_law("t**2")
    assert law.scalar_function(1) is law._scalar_function(1)
    assert float(law.scalar_function(1)(3.0)) == 6.0
    for bad in (3, -1, True):
        with pytest.raises(ValueError, match="order must be 0, 1 or 2"):
            law.scalar_function(bad)
