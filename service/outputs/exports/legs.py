"""Waypoints chosen from a plan: straight legs an autopilot flies that stay within a tolerance
of the planned path and keep every clearance (checked on the legs, not assumed).

The plan as answered is its trajectory sampled at ``options.samples`` times; between samples it
is the cubic Hermite curve through the positions with the velocities over ground
(Fossen's J(psi): xdot = u cos psi - v sin psi, ydot = u sin psi + v cos psi), evaluated on a
dense grid of :data:`SUBSTEPS` points per sample interval. A leg runs from waypoint i at its
plan time t_i to waypoint j at t_j at the constant speed |p_j - p_i| / (t_j - t_i): what the
autopilot is told by the ``MAV_CMD_DO_CHANGE_SPEED`` item before it.

Each leg is checked:

* **tolerance**: its Hausdorff distance to the dense path between its ends (shapely, both
  directions, densified) is at most ``tolerance``;
* **clearance**: against a zone or the region exactly (shapely's distance from the segment to
  the zone's certified polygon, and no crossing into it), and against every obstacle by a
  dense scan of its distance at the leg's position at each grid time.

A leg that fails its tolerance is split at the path point farthest from it (Douglas-Peucker).
A leg too close to an obstacle is split at its worst time while the deficit is large; a small
deficit (a chord cutting the corner of an active keep-out, whose sagitta never vanishes) moves
both of its inner ends away from the obstacle by the deficit (along the distance's gradient),
and everything is checked again, until every leg passes or :data:`MAX_ROUNDS` is reached
(:class:`LegsNotClear`).
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import shapely
from numpy.typing import NDArray
from scipy.interpolate import CubicHermiteSpline

from solvers.obstacles import Obstacle

FloatArray = NDArray[np.float64]

#: Dense points per sample interval of the answered trajectory.
SUBSTEPS = 8
#: Rounds of checking and fixing the legs before giving up.
MAX_ROUNDS = 400
#: Most waypoints of one mission.
MAX_WAYPOINTS = 5000
#: A deficit above this fraction of the tolerance splits the leg; below it, moves its ends.
SPLIT_FRACTION = 0.1
#: Extra distance (m) a moved waypoint is given beyond the deficit it repairs.
PUSH_SLACK = 1e-4


class LegsNotClear(ValueError):
    """No waypoints within the rounds that keep every leg within tolerance and clear."""


@dataclass(frozen=True)
class Reference:
    """The plan, dense: times ``t`` (n,) (s), positions ``p`` (2, n) (m, x north, y east)."""

    t: FloatArray
    p: FloatArray


@dataclass(frozen=True)
class Mission:
    """Waypoints: plan times ``t`` (m,) (s), positions ``p`` (2, m) (m), the dense index of
    each (``index``, (m,)), each leg's speed ``speed`` (m - 1,) (m/s), and per obstacle the
    smallest distance the legs keep (``clearance``: name -> (required, reached), m)."""

    t: FloatArray
    p: FloatArray
    index: tuple[int, ...]
    speed: FloatArray
    clearance: dict[str, tuple[float, float]]


def reference(trajectory: Mapping[str, Sequence[float]]) -> Reference:
    """The dense plan of an answer's ``trajectory`` (t, x, y, psi, u, v lists, n >= 2)."""
    t = np.asarray(trajectory["t"], dtype=float)
    x, y, psi, u, v = (np.asarray(trajectory[k], dtype=float) for k in ("x", "y", "psi", "u", "v"))
    xdot = u * np.cos(psi) - v * np.sin(psi)
    ydot = u * np.sin(psi) + v * np.cos(psi)
    fine = np.concatenate(
        [np.linspace(a, b, SUBSTEPS, endpoint=False) for a, b in itertools.pairwise(t)] + [t[-1:]]
    )
    px = CubicHermiteSpline(t, x, xdot)(fine)
    py = CubicHermiteSpline(t, y, ydot)(fine)
    return Reference(fine, np.vstack([px, py]))


def _leg_points(ref: Reference, i: int, j: int, a: FloatArray, b: FloatArray) -> FloatArray:
    """The leg's positions (2, j - i + 1) at the dense times t_i..t_j, flown at constant
    speed from a (at t_i) to b (at t_j)."""
    s = (ref.t[i : j + 1] - ref.t[i]) / (ref.t[j] - ref.t[i])
    return a[:, None] + s[None, :] * (b - a)[:, None]


@dataclass(frozen=True)
class _Fault:
    """What is wrong with a leg: ``split`` a dense index to add, or ``push`` a direction
    (2,) and distance (m) to move its inner ends by."""

    split: int | None = None
    push: FloatArray | None = None
    by: float = 0.0


def _deviation(ref: Reference, i: int, j: int, a: FloatArray, b: FloatArray) -> float:
    leg = shapely.LineString([a, b])
    path = shapely.LineString(ref.p[:, i : j + 1].T) if j > i else shapely.Point(ref.p[:, i])
    return float(shapely.hausdorff_distance(leg, path, densify=0.05))


def _farthest(ref: Reference, i: int, a: FloatArray, b: FloatArray, j: int) -> int:
    """The dense index in (i, j) of the path point farthest from the segment ab."""
    pts = ref.p[:, i + 1 : j]
    d = b - a
    length2 = float(d @ d)
    s = np.clip(((pts - a[:, None]).T @ d) / length2, 0, 1) if length2 > 0 else np.zeros(j - i - 1)
    near = a[:, None] + s[None, :] * d[:, None]
    return i + 1 + int(np.argmax(np.hypot(*(pts - near))))


def _gradient(ob: Obstacle, q: FloatArray, t: float) -> FloatArray:
    """The unit direction in which ob's distance grows fastest at q (2,) at time t."""
    h = 1e-4
    probes = q[:, None] + h * np.array([[1.0, -1.0, 0.0, 0.0], [0.0, 0.0, 1.0, -1.0]])
    d = ob.distances(probes, np.full(4, t))
    g = np.array([d[0] - d[1], d[2] - d[3]])
    n = float(np.hypot(*g))
    return g / n if n > 0 else np.array([1.0, 0.0])


def _clearance(
    ob: Obstacle, ref: Reference, i: int, j: int, a: FloatArray, b: FloatArray
) -> tuple[float, int, float]:
    """(distance reached, dense index of the worst point, time of it) of the leg from ob."""
    q = _leg_points(ref, i, j, a, b)
    d = ob.distances(q, ref.t[i : j + 1])
    k = int(np.argmin(d))
    best, at = float(d[k]), i + k
    static = ob.leg_distance(a, b)  # a static obstacle: the segment's exact distance too
    if static is not None:
        exact, near = static
        if exact < best:
            length = float(np.hypot(*(b - a)))
            s = float(np.hypot(*(near - a))) / length if length > 0 else 0.0
            best, at = exact, i + round(s * (j - i))
    return best, at, float(ref.t[at])


def _fault(
    ref: Reference,
    obstacles: Sequence[Obstacle],
    tolerance: float,
    i: int,
    j: int,
    a: FloatArray,
    b: FloatArray,
) -> _Fault | None:
    if j - i > 1 and _deviation(ref, i, j, a, b) > tolerance:
        return _Fault(split=_farthest(ref, i, a, b, j))
    for ob in obstacles:
        reached, at, t = _clearance(ob, ref, i, j, a, b)
        deficit = ob.clearance - reached
        if deficit <= 0:
            continue
        if j - i > 1 and (deficit > SPLIT_FRACTION * tolerance or reached <= 0):
            return _Fault(split=min(max(at, i + 1), j - 1))
        q = _leg_points(ref, i, j, a, b)[:, at - i]
        return _Fault(push=_gradient(ob, q, t), by=deficit + PUSH_SLACK)
    return None


def choose_waypoints(ref: Reference, obstacles: Sequence[Obstacle], tolerance: float) -> Mission:
    """Waypoints whose legs stay within ``tolerance`` (m) of the dense plan and keep every
    obstacle's clearance; LegsNotClear if none are found within MAX_ROUNDS."""
    n = ref.t.size
    index = [0, n - 1]
    pos: dict[int, FloatArray] = {k: ref.p[:, k].copy() for k in index}
    for _ in range(MAX_ROUNDS):
        faults = [
            (k, f)
            for k in range(len(index) - 1)
            if (f := _fault(ref, obstacles, tolerance, index[k], index[k + 1],
                            pos[index[k]], pos[index[k + 1]])) is not None
        ]  # fmt: skip
        if not faults:
            return _mission(ref, obstacles, index, pos)
        for k, f in faults:
            if f.split is not None:
                pos[f.split] = ref.p[:, f.split].copy()
            else:
                assert f.push is not None
                for end in (index[k], index[k + 1]):
                    if 0 < end < n - 1:  # the start and the goal stay where they are
                        pos[end] = pos[end] + f.by * f.push
        index = sorted(pos)
        if len(index) > MAX_WAYPOINTS:
            break
    raise LegsNotClear(
        f"no waypoints found whose legs keep every clearance within {tolerance:g} m of the "
        f"plan (after {MAX_ROUNDS} rounds); try a larger tolerance"
    )


def _mission(
    ref: Reference, obstacles: Sequence[Obstacle], index: list[int], pos: dict[int, FloatArray]
) -> Mission:
    t = ref.t[index]
    p = np.column_stack([pos[k] for k in index])
    speed = np.hypot(*np.diff(p, axis=1)) / np.diff(t)
    kept: dict[str, tuple[float, float]] = {}
    for ob in obstacles:
        reached = min(
            _clearance(ob, ref, index[k], index[k + 1], p[:, k], p[:, k + 1])[0]
            for k in range(len(index) - 1)
        )
        kept[ob.name] = (float(ob.clearance), reached)
    return Mission(t, p, tuple(index), speed, kept)


def mission_summary(mission: Mission) -> dict[str, Any]:
    """A JSON summary: waypoint count and each obstacle's required and reached distance."""
    return {
        "waypoints": int(mission.t.size),
        "clearance": {k: {"required": r, "reached": d} for k, (r, d) in mission.clearance.items()},
    }
