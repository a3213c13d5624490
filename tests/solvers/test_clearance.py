"""Enclosures and the rigorous clearance bound, against independent oracles.

* libm: numpy's elementary functions against 50-digit mpmath values (the enclosures assume
  their error is well within LIBM_ULPS ulps);
* enclosures: every dense sample of a law (and of its derivative) lies in the bounds of the
  box, for laws drawn from the grammar (pulses, ramps, spikes and fast rotations included);
  and the bounds agree with python-flint's arb balls;
* the clearance bound: never above the minimum of a dense scan, for random paths and laws;
* plans: an ``optimal`` plan has no shortfall in a dense scan, for generated obstacles;
* swept disks: each contains the obstacle's whole motion over its cell.
"""

from __future__ import annotations

import math

import flint
import mpmath
import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from solvers.certify.clearance import CLEARANCE_RTOL, check_clearance
from solvers.certify.swept import SWEPT_RATIO, swept_disks
from solvers.direct.planner import PlanOptions, plan_collocation
from solvers.interpolant import PiecewisePolynomial
from solvers.model.problem import Problem
from solvers.motion import compile_law
from solvers.motion.enclosure import enclose
from solvers.motion.intervals import LIBM_ULPS
from tests.problems import obstacle

PROPERTY = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])

# ----------------------------------------------------------------------------- laws


def _number(lo: float, hi: float) -> st.SearchStrategy[str]:
    return st.floats(lo, hi, allow_nan=False).map(lambda v: f"{v:.6g}")


_leaf = st.one_of(st.just("t"), _number(-5, 5), st.just("pi"))


def _combine(children: st.SearchStrategy[str]) -> st.SearchStrategy[str]:
    unary = st.sampled_from(["sin", "cos", "abs", "atan2(1, {})", "exp(-({})**2)"])
    return st.one_of(
        st.tuples(children, st.sampled_from(["+", "-", "*"]), children).map(
            lambda p: f"({p[0]} {p[1]} {p[2]})"
        ),
        st.tuples(unary, children).map(
            lambda p: p[0].format(p[1]) if "{}" in p[0] else f"{p[0]}({p[1]})"
        ),
        st.tuples(children, children).map(lambda p: f"min({p[0]}, {p[1]})"),
        st.tuples(children, children).map(lambda p: f"max({p[0]}, {p[1]})"),
        st.tuples(children, children).map(lambda p: f"({p[0]}) / (2 + sin({p[1]}))"),
    )


#: laws of the grammar; sharp events: ramps, pulses, spikes, fast rotations
_random_laws = st.recursive(_leaf, _combine, max_leaves=8)
_events = st.one_of(
    st.tuples(_number(0.5, 9.5), _number(10, 1e5), _number(-8, 8)).map(
        lambda p: f"1 + {p[2]}*min(max((t - {p[0]})*{p[1]}, 0), 1)"
    ),  # a ramp of slope 1e1..1e5
    st.tuples(_number(0.5, 9.5), _number(30, 3000), _number(-6, 6)).map(
        lambda p: f"3 + {p[2]}*exp(-({p[1]}*(t - {p[0]}))**2)"
    ),  # a Gaussian pulse
    st.tuples(_number(0.5, 9.5), _number(10, 1e4), _number(-6, 6)).map(
        lambda p: f"2 + {p[2]}*max(0, 1 - {p[1]}*abs(t - {p[0]}))"
    ),  # a triangular spike
    st.tuples(_number(1, 2e4), _number(0.2, 3), _number(0, 6)).map(
        lambda p: f"5 + {p[1]}*cos({p[0]}*t + {p[2]})"
    ),  # a fast rotation
)
LAWS = st.one_of(_random_laws, _events)


# ----------------------------------------------------------------------------- libm


@pytest.mark.parametrize("name", ["exp", "log", "sin", "cos", "tan", "arctan2", "power"])
def test_numpy_elementary_functions_are_within_the_assumed_ulps(name: str) -> None:
    rng = np.random.default_rng(1)
    x = np.concatenate([rng.uniform(-50, 50, 400), 10 ** rng.uniform(-8, 7, 400)])
    y = rng.uniform(-30, 30, x.size)
    mpmath.mp.dps = 50
    if name == "exp":
        got, exact = np.exp(x), [mpmath.exp(v) for v in x]
    elif name == "log":
        x = np.abs(x) + 1e-300
        got, exact = np.log(x), [mpmath.log(v) for v in x]
    elif name in ("sin", "cos", "tan"):
        got = getattr(np, name)(x)
        exact = [getattr(mpmath, name)(mpmath.mpf(float(v))) for v in x]
    elif name == "arctan2":
        got, exact = np.arctan2(y, x), [mpmath.atan2(a, b) for a, b in zip(y, x, strict=True)]
    else:
        x, p = np.abs(x), rng.uniform(-3, 3, x.size)
        got = np.power(x, p)
        exact = [
            mpmath.power(mpmath.mpf(float(a)), mpmath.mpf(float(b)))
            for a, b in zip(x, p, strict=True)
        ]
    for g, e in zip(got, exact, strict=True):
        if not math.isfinite(g) or e == 0:
            continue
        ulps = abs(mpmath.mpf(float(g)) - e) / mpmath.mpf(float(np.spacing(abs(g))))
        assert ulps <= LIBM_ULPS / 2, (name, g, e, float(ulps))


# ----------------------------------------------------------------------------- enclosures


@PROPERTY
@given(
    LAWS,
    st.floats(0, 10),
    st.floats(-9, 0).map(lambda e: 10.0**e),
)
@example("2 + 1*max(0, 1 - 10*abs(t - 0.5))", 0.5, 0.1)  # a box starting at the kink of abs
def test_enclosure_contains_every_sample(source: str, t0: float, width: float) -> None:
    law = compile_law(source)
    t1 = min(10.0, t0 + width)
    e = enclose(law, np.array([t0]), np.array([t1]), derivative=True)
    ts = np.linspace(t0, t1, 257)
    for values, lo, hi in (
        (law.evaluate(ts), e.lo[0], e.hi[0]),
        (law.evaluate(ts, 1), e.dlo[0], e.dhi[0]),  # type: ignore[index]
    ):
        ok = np.isfinite(values)
        if e.undefined[0] or e.jump[0]:
            continue
        assert np.all(values[ok] >= lo) and np.all(values[ok] <= hi), (source, t0, t1, lo, hi)


def _arb_law(source: str, box: flint.arb) -> flint.arb:
    """The law over a ball by python-flint's arb (an independent rigorous evaluator)."""
    env = {
        "t": box,
        "pi": flint.arb(math.pi),  # the same double the law uses
        "sin": lambda a: a.sin(),
        "cos": lambda a: a.cos(),
        "exp": lambda a: a.exp(),
        "abs": lambda a: abs(a),
        "min": lambda a, b: a.min(b),
        "max": lambda a, b: a.max(b),
        "atan2": lambda a, b: flint.arb.atan2(a, b),
    }
    return _eval_tree(source, env)


def _eval_tree(source: str, env: dict[str, object]) -> flint.arb:
    import ast

    def walk(node: ast.AST) -> flint.arb:
        if isinstance(node, ast.Expression):
            return walk(node.body)
        if isinstance(node, ast.Constant):
            return flint.arb(float(node.value))
        if isinstance(node, ast.Name):
            return env[node.id]  # type: ignore[return-value]
        if isinstance(node, ast.UnaryOp):
            return -walk(node.operand)
        if isinstance(node, ast.BinOp):
            a, b = walk(node.left), walk(node.right)
            if isinstance(node.op, ast.Pow):
                return a**b
            return {ast.Add: a + b, ast.Sub: a - b, ast.Mult: a * b, ast.Div: a / b}[type(node.op)]
        if isinstance(node, ast.Call):
            fn = env[node.func.id]  # type: ignore[attr-defined]
            return fn(*[walk(a) for a in node.args])  # type: ignore[operator]
        raise AssertionError(type(node))

    return walk(ast.parse(source, mode="eval"))


@settings(max_examples=80, deadline=None)
@given(_events, st.floats(0, 9.99))
def test_enclosure_of_a_point_meets_arb(source: str, t: float) -> None:
    """At a point, our bounds and arb's ball both contain the exact value: they intersect,
    and ours are within a few ulps."""
    law = compile_law(source)
    e = enclose(law, np.array([t]), np.array([t]))
    ball = _arb_law(source, flint.arb(t))
    lo, hi = float(ball.lower()), float(ball.upper())
    assert e.lo[0] <= hi and lo <= e.hi[0], (source, t, e.lo[0], e.hi[0], lo, hi)
    # a few ulps, plus the range-reduction slack of a trigonometric function of a large angle
    assert e.hi[0] - e.lo[0] <= 1e-10 * max(1.0, abs(e.lo[0]))


# ----------------------------------------------------------------------------- the bound


def _random_path(rng: np.random.Generator, pieces: int) -> PiecewisePolynomial:
    breaks = np.sort(np.concatenate([[0.0, 10.0], rng.uniform(0, 10, pieces - 1)]))
    knots = np.cumsum(rng.normal(0, 1.5, (pieces + 1, 2)), axis=0) + 5
    slopes = rng.normal(0, 2, (pieces + 1, 2))
    h = np.diff(breaks)[:, None]
    p0, p1, m0, m1 = knots[:-1], knots[1:], slopes[:-1] * h, slopes[1:] * h
    c = np.stack([p0, m0, 3 * (p1 - p0) - 2 * m0 - m1, 2 * (p0 - p1) + m0 + m1], axis=2)
    return PiecewisePolynomial(breaks, c)  # cubic Hermite: C1, shape (pieces, 2, 4)


@PROPERTY
@given(LAWS, LAWS, st.integers(1, 30), st.integers(0, 2**31 - 1), st.floats(0.2, 4))
def test_lower_bound_never_exceeds_the_true_minimum(
    sx: str, sy: str, pieces: int, seed: int, clearance: float
) -> None:
    path = _random_path(np.random.default_rng(seed), pieces)
    ob = obstacle("ob", sx, sy, clearance)
    rep = check_clearance(path, ob)
    t = np.linspace(0, 10, 400_001)
    p, o = path(t), ob.position(t)
    scan = float(np.min(np.hypot(p[0] - o[0], p[1] - o[1])))
    assert rep.lower_bound <= scan + 1e-12 * max(1.0, scan), (sx, sy, rep, scan)
    assert rep.lower_bound <= rep.min_distance
    assert rep.min_distance <= scan + 2e-5 * max(1.0, scan) or not rep.proven, (rep, scan)
    if rep.satisfied:
        assert scan >= clearance * (1 - CLEARANCE_RTOL)


def _interval_samples(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Random intervals with exact zeros, negative, straddling and tiny ones among them."""
    a = rng.normal(0, 3, n) * 10.0 ** rng.integers(-300, 300, n) * (rng.random(n) < 0.9)
    b = a + np.abs(rng.normal(0, 3, n)) * (rng.random(n) < 0.8)
    return a, b


def test_fast_interval_sum_is_sum_bounds_exactly() -> None:
    """add() keeps only the bounds it needs of sum_bounds: the same doubles."""
    from solvers.motion.intervals import add, sum_bounds

    rng = np.random.default_rng(3)
    alo, ahi = _interval_samples(rng, 200_000)
    blo, bhi = _interval_samples(rng, 200_000)
    blo[::7], bhi[::7] = -alo[::7], -alo[::7]  # exact zero sums
    lo, hi, _, _ = add(alo, ahi, blo, bhi)
    np.testing.assert_array_equal(lo, sum_bounds(alo, blo)[0])
    np.testing.assert_array_equal(hi, sum_bounds(ahi, bhi)[1])


def test_horner_product_by_a_nonnegative_interval_is_the_interval_product() -> None:
    """The two-product form used for the local coordinate s >= 0 gives exactly the general
    four-product interval multiplication's bounds."""
    from solvers.certify.paths import times_nonnegative
    from solvers.motion.intervals import mul

    rng = np.random.default_rng(4)
    lo, hi = _interval_samples(rng, 200_000)
    s_lo = np.abs(rng.random(200_000) * (rng.random(200_000) < 0.8))
    s_hi = s_lo + rng.random(200_000) * (rng.random(200_000) < 0.8)
    got = times_nonnegative(lo, hi, (s_lo, s_hi))
    want = mul(lo, hi, s_lo, s_hi)
    np.testing.assert_array_equal(got[0], want[0])
    np.testing.assert_array_equal(got[1], want[1])


@pytest.mark.parametrize("seed", range(40))
def test_wide_splits_agree_with_fourfold_splits(seed: int, monkeypatch: pytest.MonkeyPatch) -> None:
    """Few live boxes are split up to 64-fold instead of 4-fold: on random paths and laws the
    verdict is the same, both bounds are proven within the settling gap of the distance found
    (which agrees), and neither is above a dense scan."""
    import solvers.certify.bounds as bounds

    rng = np.random.default_rng(seed)
    laws = ["5 + 2*sin(t)", "3 + 0.5*t", "6", "4 + cos(3*t) * t / 5", "5 - abs(t - 4)"]
    path = _random_path(rng, int(rng.integers(1, 40)))
    t = np.linspace(0, 10, 400_001)
    p = path(t)
    ob = obstacle("ob", str(rng.choice(laws)), str(rng.choice(laws)), 1.0)
    o = ob.position(t)
    scan = float(np.min(np.hypot(p[0] - o[0], p[1] - o[1])))
    ob = obstacle("ob", ob.x.source, ob.y.source, float(scan * rng.uniform(0.9, 1.1)))
    wide = check_clearance(path, ob)
    monkeypatch.setattr(bounds, "MAX_SPLIT", bounds.SPLIT)
    narrow = check_clearance(path, ob)
    assert wide.satisfied == narrow.satisfied
    assert wide.proven and narrow.proven
    assert wide.min_distance == pytest.approx(narrow.min_distance, rel=1e-9)
    for rep in (wide, narrow):
        assert rep.lower_bound <= scan + 1e-12 * max(1.0, scan)
        gap = max(bounds.GAP_RTOL * ob.clearance, 1e-5 * abs(rep.min_distance - ob.clearance))
        assert rep.min_distance - rep.lower_bound <= 2 * gap
        assert rep.min_distance <= scan + 1e-9


# ----------------------------------------------------------------------------- plans


def _scan_minimum(plan_states: PiecewisePolynomial, ob: object) -> float:
    t = np.linspace(0, 10, 1_000_001)
    p, o = plan_states(t), ob.position(t)  # type: ignore[attr-defined]
    return float(np.min(np.hypot(p[0] - o[0], p[1] - o[1])))


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_events, st.sampled_from(["6", "4 + 0.3*t", "5"]), st.floats(0.5, 1.5))
def test_no_optimal_plan_has_a_shortfall(sx: str, sy: str, clearance: float) -> None:
    ob = obstacle("ob1", sx, sy, clearance)
    problem = Problem(
        start=(0, 0, 0, 0, 0, 0),
        goal=(10, 10, 0, 0, 0, 0),
        horizon=10.0,
        obstacles=(ob,),
        limits=(700.0, None, None),
    )
    t = np.linspace(0, 10, 2001)
    for end in (0, -1):  # a start or goal inside the keep-out is not plannable
        centre = ob.position(t[[end]])[:, 0]
        if (
            math.hypot(*(problem.start_array[:2] if end == 0 else problem.goal_array[:2]) - centre)
            < clearance
        ):
            return
    res = plan_collocation(problem, PlanOptions(nodes=40, max_starts=3, max_wall_time=20))
    (rep,) = res.clearance
    scan = _scan_minimum(res.trajectory.states, ob)
    assert rep.lower_bound <= scan + 1e-12
    if res.status == "optimal":
        assert scan >= clearance * (1 - CLEARANCE_RTOL), (sx, sy, clearance, rep, scan)


# ----------------------------------------------------------------------------- swept disks


@settings(max_examples=60, deadline=None)
@given(_events, _events, st.floats(0.2, 3), st.integers(5, 60))
def test_swept_disks_contain_the_obstacle_over_each_cell(
    sx: str, sy: str, clearance: float, n: int
) -> None:
    ob = obstacle("ob", sx, sy, clearance)
    times = np.sort(np.random.default_rng(n).uniform(0, 10, n))
    centres, radii = swept_disks(ob, times, 10.0)
    mids = 0.5 * (times[1:] + times[:-1])
    lo, hi = np.concatenate([[0.0], mids]), np.concatenate([mids, [10.0]])
    for i in range(n):
        t = np.linspace(lo[i], hi[i], 2001)
        o = ob.position(t)
        if radii[i] == 0:  # a slow cell: the point's own position
            np.testing.assert_array_equal(centres[:, i], ob.position(times[i : i + 1])[:, 0])
        else:
            assert radii[i] > SWEPT_RATIO * clearance
            reach = np.hypot(o[0] - centres[0, i], o[1] - centres[1, i])
            assert np.all(reach <= radii[i]), (sx, sy, i)


def test_products_and_quotients_that_underflow_to_zero_are_rounded_outward() -> None:
    """A zero from gradual underflow is not exact: the bounds must still contain the real
    result (found by the track enclosure's property test with subnormal samples)."""
    from fractions import Fraction

    from solvers.motion import intervals as iv

    tiny = np.array([5e-324, -5e-324, 1e-320])
    half = np.array([0.5, 0.5, 1e-10])
    lo, hi, _, _ = iv.mul(tiny, tiny, half, half)
    for a, b, bound_lo, bound_hi in zip(tiny, half, lo, hi, strict=True):
        assert Fraction(bound_lo) <= Fraction(a) * Fraction(b) <= Fraction(bound_hi)
    lo, hi, _, _ = iv.div(tiny, tiny, 1 / half, 1 / half)
    for a, b, bound_lo, bound_hi in zip(tiny, 1 / half, lo, hi, strict=True):
        assert Fraction(bound_lo) <= Fraction(a) / Fraction(b) <= Fraction(bound_hi)
    # an exact zero factor stays an exact zero
    zero = np.zeros(3)
    lo, hi, _, _ = iv.mul(zero, zero, half, half)
    assert np.all(lo == 0) and np.all(hi == 0)
