"""Every kind the service knows through every member of the obstacle protocol.

The kinds are listed from the package (:func:`listed_kinds`), the members from the protocol
class itself: a new kind without an example here, or a new member without a check, fails.
Each check compares a member with what the kind's own data says (its centre, its polygon
through shapely) or with another member (the NLP's rows against the distances).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import casadi as ca
import numpy as np
import pytest
import shapely
from shapely import affinity
from shapely.geometry import box

from solvers.interpolant import PiecewisePolynomial
from solvers.motion import compile_law, track_coordinates
from solvers.obstacles import Obstacle, Widening, moving_circle, other_vehicle
from solvers.obstacles.base import Obstacle as Protocol
from solvers.obstacles.moving_zone import MovingZone
from solvers.obstacles.zone import Region, Zone
from tests.solvers.test_replan_kinds import case1_plan, listed_kinds

T = 10.0
TIMES = np.linspace(0.0, T, 41)


def _track_xy() -> tuple[Any, Any]:
    t = np.linspace(0.0, 12.0, 25)
    return track_coordinates(t, 2.1 * t, 11 - 2.1 * t, "constant_velocity")


EXAMPLES: dict[str, Callable[[], Obstacle]] = {
    "circle": lambda: moving_circle("c", compile_law("2.1*t"), compile_law("11 - 2.1*t"), 2.0),
    "track": lambda: moving_circle("tr", *_track_xy(), 2.0),
    "uncertain_track": lambda: moving_circle(
        "u", *_track_xy(), 2.0, Widening(tuple(np.linspace(0, 12, 25)), (0.3,) * 25, 0.1, 2.0)
    ),
    "zone": lambda: Zone("z", box(4, 4, 6, 8), 1.0, ("zones", 0)),
    "region": lambda: Region("r", box(-5, -5, 25, 25), 0.5, ("region",)),
    "moving_zone": lambda: MovingZone(
        "m", compile_law("2.1*t"), compile_law("11 - 2.1*t"), box(-1, -3, 4, 1), 0.5
    ),
    "vehicle": lambda: other_vehicle("v", case1_plan(), 2.0),
}
#: the moving zone's course (rad): of the law's velocity (2.1, -2.1)
MOVING_COURSE = -math.pi / 4
#: a path (x, y rows of a piecewise cubic, 6 state rows) from (0, 0) to (20, 0) (m)
PATH = PiecewisePolynomial(
    np.array([0.0, 5.0, 10.0]),
    np.array([[[0, 10, 0, 0], [0, 0, 0, 0]] + [[0, 0, 0, 0]] * 4,
              [[10, 10, 0, 0], [0, 0, 0, 0]] + [[0, 0, 0, 0]] * 4], dtype=float),
)  # fmt: skip


def test_every_kind_has_an_example_and_every_member_a_check() -> None:
    assert listed_kinds().keys() == EXAMPLES.keys()
    members = {n for n in vars(Protocol) if not n.startswith("_")}
    assert members == set(CHECKS), members ^ set(CHECKS)


def _points() -> np.ndarray:
    return np.asarray(PATH(TIMES))[:2]


def _distance_oracle(ob: Obstacle, p: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The distance of each point from the kind's own data (its centre, its polygon)."""
    geometry = getattr(ob, "certified_geometry", None)
    if geometry is not None:
        return np.asarray(shapely.distance(geometry, shapely.points(p[0], p[1])))
    if ob.kind == "moving_zone":  # the polygon moved by shapely's affinity, per time
        frame = ob.geometry  # type: ignore[attr-defined]
        turned = affinity.rotate(frame, MOVING_COURSE, origin=(0, 0), use_radians=True)
        return np.array([
            affinity.translate(turned, 2.1 * ti, 11 - 2.1 * ti).distance(shapely.Point(*pi))
            for ti, pi in zip(t, p.T, strict=True)
        ])  # fmt: skip
    d = np.hypot(p[0] - 2.1 * t, p[1] - 11 + 2.1 * t)
    widening = getattr(ob, "widening", None)
    return d - (widening.at(t) if widening is not None else 0.0)


def check_names(ob: Obstacle) -> None:
    assert isinstance(ob.name, str) and ob.name and ob.clearance > 0 and isinstance(ob.kind, str)


def check_shape(ob: Obstacle) -> None:
    hash(ob.shape)
    pos = ca.SX.sym("p", 2, TIMES.size)
    rows = ob.shape.rows(pos)
    keep = ob.keep_out(TIMES, T)
    assert rows.parameters.shape[0] == keep.parameters.size
    assert rows.rows.shape[0] == keep.lower.size == keep.upper.size
    start = ob.keep_out_start(TIMES, _points())
    assert rows.variables.shape[0] == start.size
    # the rows at the path's points and the start of the kind's variables: within bounds
    # exactly where the points keep the clearance (a circle's rows; a zone's with its best
    # directions are checked by the plans themselves)
    if ob.shape.pointwise:
        f = ca.Function("g", [pos, rows.parameters], [rows.rows])
        g = np.asarray(f(_points(), keep.parameters)).ravel()
        d = _distance_oracle(ob, _points(), TIMES)
        assert np.array_equal(g >= keep.lower, d >= ob.clearance - 1e-9) or np.allclose(
            d, ob.clearance
        )


def check_admission(ob: Obstacle) -> None:
    far = ("start", (30.0, -30.0, 0, 0, 0, 0), 0.0) if ob.kind != "region" else None
    inside = ("start", (0.0, 0.0, 0, 0, 0, 0), 0.0)
    good = far if far is not None else inside
    ob.check(0, T, [good])
    ob.check_ends([good])
    bad = ("goal", (5.0, 6.0, 0, 0, 0, 0), 0.0) if ob.kind == "zone" else None
    if ob.kind == "region":
        bad = ("goal", (100.0, 0.0, 0, 0, 0, 0), 0.0)
    if ob.kind in ("circle", "track", "uncertain_track", "moving_zone", "vehicle"):
        bad = ("goal", (0.0, 11.0, 0, 0, 0, 0), 0.0)
    with pytest.raises(Exception) as exc:
        ob.check_ends([bad])
    assert getattr(exc.value, "loc", None) == ("goal",)


def check_widened(ob: Obstacle) -> None:
    grown = ob.widened(0.5)
    assert grown.clearance == pytest.approx(ob.clearance + 0.5) and grown.kind == ob.kind
    assert grown.identity() != ob.identity()


def check_identity(ob: Obstacle) -> None:
    assert hash(ob.identity()) == hash(EXAMPLES[ob.kind]().identity())


def check_reach(ob: Obstacle) -> None:
    r = ob.reach(T)
    assert r.shape[0] == 2 and np.all(np.isfinite(r))


def check_distances(ob: Obstacle) -> None:
    p = _points()
    got = ob.distances(p, TIMES)
    assert np.allclose(got, _distance_oracle(ob, p, TIMES), atol=1e-9)


def check_barrier(ob: Obstacle) -> None:
    b = ob.barrier()
    if b is not None:
        assert np.allclose(b.position(TIMES), np.vstack([2.1 * TIMES, 11 - 2.1 * TIMES]))


def check_certify(ob: Obstacle) -> None:
    report = ob.certify(PATH, 30.0)
    t = np.linspace(0.0, T, 20001)
    scan = float(np.min(_distance_oracle(ob, np.asarray(PATH(t))[:2], t)))
    assert report.proven
    assert report.lower_bound - report.required <= scan - ob.clearance + 1e-9  # a lower bound
    assert (
        report.satisfied == (scan >= ob.clearance * (1 - 1e-6)) or abs(scan - ob.clearance) < 1e-6
    )


def check_guesses(ob: Obstacle) -> None:
    line = np.vstack([np.linspace(0, 20, TIMES.size), np.zeros(TIMES.size)])
    for dt, dx, dy in ob.detours(TIMES, line, np.gradient(line, TIMES, axis=1)):
        assert 0 <= dt <= T and np.isfinite(dx) and np.isfinite(dy)
    assert all(isinstance(w, int) for w in ob.winding(TIMES, _points()))
    assert ob.anchors().shape[0] == 2
    outline = ob.outline()
    assert outline is None or outline.is_valid


def check_sketch(ob: Obstacle) -> None:
    sk = ob.sketch(TIMES)
    assert sk.name == ob.name and sk.kind == ob.kind and sk.clearance == ob.clearance
    assert sk.outline_only == (ob.kind == "region")
    if sk.centres.size:
        assert np.allclose(sk.centres, np.vstack([2.1 * TIMES, 11 - 2.1 * TIMES]), atol=1e-9)


def check_screened(ob: Obstacle) -> None:
    near = ob.screened([_points()])
    far = ob.screened([_points() + 1e4])
    assert near.kind == far.kind == ob.kind
    p = _points()
    # the certificate is the whole obstacle's whatever the screening
    assert far.certify(PATH, 30.0).lower_bound == ob.certify(PATH, 30.0).lower_bound
    assert np.allclose(near.distances(p, TIMES), ob.distances(p, TIMES))


def check_window(ob: Obstacle) -> None:
    w = ob.window(2.5)
    assert w.kind == ob.kind and w.clearance == ob.clearance
    p = _points()
    assert np.allclose(w.distances(p, TIMES), ob.distances(p, TIMES + 2.5), atol=1e-9)


def check_leg_distance(ob: Obstacle) -> None:
    a, b = np.array([0.0, 0.0]), np.array([20.0, 0.0])
    got = ob.leg_distance(a, b)
    geometry = getattr(ob, "certified_geometry", None)
    if geometry is None:
        assert got is None  # it moves: the leg's samples measure it
    else:
        assert got is not None
        want = float(shapely.distance(shapely.LineString([a, b]), geometry))
        assert got[0] == pytest.approx(want) or got[0] == -1.0


CHECKS: dict[str, Callable[[Obstacle], None]] = {
    "name": check_names, "clearance": check_names, "kind": check_names,
    "shape": check_shape, "keep_out": check_shape, "keep_out_start": check_shape,
    "check": check_admission, "check_ends": check_admission,
    "widened": check_widened, "identity": check_identity, "reach": check_reach,
    "distances": check_distances, "barrier": check_barrier, "certify": check_certify,
    "detours": check_guesses, "winding": check_guesses, "anchors": check_guesses,
    "outline": check_guesses, "sketch": check_sketch, "screened": check_screened,
    "window": check_window, "leg_distance": check_leg_distance,
}  # fmt: skip


@pytest.mark.parametrize("kind", sorted(EXAMPLES))
@pytest.mark.parametrize("check", sorted(set(CHECKS.values()), key=lambda f: f.__name__))
def test_a_kind_answers_every_member(kind: str, check: Callable[[Obstacle], None]) -> None:
    check(EXAMPLES[kind]())
