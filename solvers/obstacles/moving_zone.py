"""A moving zone: a polygon in a vessel's own frame that moves rigidly with the vessel,
translated along its motion (a law or a track) and turned to its course. The rules of the
road become these: the region ahead of a crossing vessel's bow, off a head-on vessel's
starboard beam, round a vessel being overtaken (:mod:`solvers.colregs`).

**The frame.** x ahead along the vessel's course, y to its starboard side (m): Fossen's body
axes in the project's NED plane (x north, y east).
At time t the vessel's reference point is o(t) = (x(t), y(t)) and its course theta(t) =
atan2(y'(t), x'(t)) (``rest`` where its velocity is zero): the zone is o(t) + R(theta(t)) P.

**In the NLP** as a static zone (:mod:`.zone`): the polygon cut into convex pieces, one
separating direction per (constraint point, piece) and rows d . (p - v) >= c at each piece's
vertices v, which here are the vertices moved to each point's time (parameters per point).

**The certificate** is :func:`solvers.certify.moving_polygon.check_moving_polygon_clearance`:
the distance from the path to the moving polygon, proven in continuous time, rounding included.

**The indirect method** has no costate term for it (:meth:`MovingZone.barrier` is None).
"""

from __future__ import annotations

import math
from collections.abc import Hashable, Sequence
from dataclasses import dataclass, replace
from functools import cached_property
from typing import Self

import casadi as ca
import numpy as np
import shapely
from shapely.geometry import Polygon
from shapely.geometry.base import BaseGeometry

from solvers.certify.clearance import ClearanceReport, MovingCentre
from solvers.certify.moving_polygon import check_moving_polygon_clearance
from solvers.interpolant import PiecewisePolynomial
from solvers.model.problem import ProblemError
from solvers.motion import Motion, MotionLawError, check_law
from solvers.obstacles.base import Detour, End, FloatArray, KeepOut, KeepOutRows, Sketch
from solvers.obstacles.zone import Zone, ZoneError, convex_pieces


@dataclass(frozen=True)
class MovingZoneShape:
    """A moving zone's NLP part: convex pieces of ``sizes[j]`` vertices each, moved per point.

    ``rows(pos)`` (pos (2, n)): parameters the vertices at every point, W (2 sum(sizes), n)
    as vec(W) (per point: x_0, y_0, x_1, y_1, ...); variables the directions D (2 pieces, n)
    as vec(D); rows as :class:`solvers.obstacles.zone.ZoneShape`'s, each over all the points:
    shape ((sum(sizes) + pieces) n, 1)."""

    sizes: tuple[int, ...]
    pointwise: bool = False

    def rows(self, pos: ca.SX) -> KeepOutRows:
        k, n = len(self.sizes), pos.shape[1]
        w = ca.SX.sym("W", 2 * sum(self.sizes), n)
        d = ca.SX.sym("d", 2 * k, n)
        out, first = [], 0
        for j, size in enumerate(self.sizes):
            a, b = d[2 * j, :], d[2 * j + 1, :]
            for i in range(first, first + size):
                out.append(a * (pos[0, :] - w[2 * i, :]) + b * (pos[1, :] - w[2 * i + 1, :]))
            out.append(a**2 + b**2)
            first += size
        g = ca.vec(ca.vertcat(*out).T) if out else ca.SX(0, 1)
        return KeepOutRows(ca.vec(w), g, ca.vec(d))


def rotation(course: FloatArray) -> tuple[FloatArray, FloatArray]:
    """cos and sin of the courses (n,) (rad)."""
    return np.cos(course), np.sin(course)


@dataclass(frozen=True)
class MovingZone:
    """A polygon ``geometry`` in the vessel's frame (m; see the module) moved with the vessel
    whose reference point moves by ``x``, ``y`` (:data:`solvers.motion.Motion`), kept
    ``clearance`` (m, > 0) from. ``rest`` is its course (rad) where it is at rest;
    ``passage`` a point of the vessel's frame (m) the multi-start's detour passes through
    (the side a rule requires), or None; ``field`` where it is in the request."""

    name: str
    x: Motion
    y: Motion
    geometry: BaseGeometry
    clearance: float
    rest: float = 0.0
    passage: tuple[float, float] | None = None
    field: tuple[str | int, ...] = ("obstacles",)

    kind = "moving_zone"

    # ------------------------------------------------------------------ motion
    def position(self, t: FloatArray, order: int = 0) -> FloatArray:
        """The vessel's reference point (or its derivative) at times t (n,): shape (2, n)."""
        tt = np.atleast_1d(np.asarray(t, dtype=float))
        return np.vstack([self.x.evaluate(tt, order), self.y.evaluate(tt, order)])

    def course(self, t: FloatArray) -> FloatArray:
        """The vessel's course theta (n,) (rad) at times t: of its velocity, ``rest`` where
        that is zero."""
        v = self.position(t, 1)
        moving = np.hypot(v[0], v[1]) > 0
        return np.where(moving, np.arctan2(v[1], v[0]), self.rest)

    def local(self, pos: FloatArray, times: FloatArray) -> FloatArray:
        """Positions pos (2, n) at times (n,) seen from the vessel: R(theta)^T (p - o)."""
        w = pos - self.position(times)
        c, s = rotation(self.course(times))
        return np.vstack([c * w[0] + s * w[1], -s * w[0] + c * w[1]])

    def world(self, points: FloatArray, times: FloatArray) -> FloatArray:
        """Points of the vessel's frame, (2, k), at each time (n,): shape (n, 2, k) (m)."""
        o = self.position(times)
        c, s = rotation(self.course(times))
        wx = o[0][:, None] + c[:, None] * points[0] - s[:, None] * points[1]
        wy = o[1][:, None] + s[:, None] * points[0] + c[:, None] * points[1]
        return np.stack([wx, wy], axis=1)

    @cached_property
    def pieces(self) -> list[Polygon]:
        """The polygon's convex pieces in the vessel's frame (:func:`convex_pieces`)."""
        return convex_pieces(self.geometry)

    @cached_property
    def piece_vertices(self) -> FloatArray:
        """The pieces' vertices, piece after piece, shape (2, sum of their counts) (m)."""
        xy = [shapely.get_coordinates(p.exterior)[:-1] for p in self.pieces]
        return np.vstack(xy).T if xy else np.zeros((2, 0))

    @property
    def shape(self) -> MovingZoneShape:
        return MovingZoneShape(tuple(len(p.exterior.coords) - 1 for p in self.pieces))

    # ------------------------------------------------------------------ admission
    def check(self, index: int, horizon: float, ends: Sequence[End]) -> None:
        """The clearance finite and > 0, both laws proven on [0, horizon], the polygon valid
        and cut into convex pieces, and no end inside the keep-out at its time."""
        if not (math.isfinite(self.clearance) and self.clearance > 0):
            got = f"expected a finite clearance > 0 m, got {self.clearance}"
            raise ProblemError((*self.field, "clearance"), got)
        for law in (self.x, self.y):
            try:
                check_law(law, horizon)
            except MotionLawError as exc:
                raise ProblemError(self.field, str(exc)) from exc
        if not (self.geometry.is_valid and not self.geometry.is_empty):
            raise ProblemError((*self.field, "geometry"), "expected a valid, non-empty polygon")
        try:
            _ = self.pieces
        except ZoneError as exc:
            raise ProblemError((*self.field, "geometry"), str(exc)) from exc
        self.check_ends(ends)

    def check_ends(self, ends: Sequence[End]) -> None:
        """No end within ``clearance`` of the zone at its time."""
        for key, state, t in ends:
            d = float(self.distances(np.array([[state[0]], [state[1]]]), np.array([t]))[0])
            if d < self.clearance:
                raise ProblemError(
                    (key,),
                    f"the {key} ({state[0]:g}, {state[1]:g}) is {d:.6g} m from moving zone "
                    f"{self.name!r} at t = {t:g} s: it requires {self.clearance:g} m",
                )

    def window(self, t: float) -> Self:
        """Both motions shifted to the local time tau = t' - t."""
        return replace(self, x=self.x.shifted(t), y=self.y.shifted(t))

    def screened(self, paths: Sequence[FloatArray]) -> Self:
        return self

    def widened(self, by: float) -> Self:
        return replace(self, clearance=self.clearance + by)

    def identity(self) -> Hashable:
        return (self.x.source, self.y.source, self.geometry.wkb, self.clearance, self.rest)

    def reach(self, horizon: float) -> FloatArray:
        """The polygon's vertices at 0 and at the horizon, shape (2, 2 k)."""
        at = self.world(self.piece_vertices, np.array([0.0, horizon]))
        return np.hstack([at[0], at[1]])

    # ------------------------------------------------------------------ planning
    def distances(self, pos: FloatArray, times: FloatArray) -> FloatArray:
        q = self.local(pos, times)
        return np.asarray(shapely.distance(self.geometry, shapely.points(q[0], q[1])), dtype=float)

    def keep_out(
        self, times: FloatArray, horizon: float, margin: float = 0.0, swept: bool = False
    ) -> KeepOut:
        """The pieces' vertices at every point's time; every separation row >= clearance +
        margin, every direction's |d|^2 <= 1 (``swept`` has no other form here: the
        certificate's dips add points where the zone moves between them)."""
        n, sizes = times.size, self.shape.sizes
        lower = np.concatenate([np.r_[np.full(m, self.clearance + margin), -np.inf] for m in sizes])
        upper = np.concatenate([np.r_[np.full(m, np.inf), 1.0] for m in sizes])
        at = self.world(self.piece_vertices, times)  # (n, 2, k)
        return KeepOut(at.transpose(0, 2, 1).ravel(), np.repeat(lower, n), np.repeat(upper, n))

    def keep_out_start(self, times: FloatArray, pos: FloatArray) -> FloatArray:
        """The static zone's start directions in the vessel's frame, turned to the world's."""
        still = Zone(self.name, self.geometry, self.clearance)
        still.__dict__["pieces"] = self.pieces
        d_local = still.keep_out_start(times, self.local(pos, times))
        n, k = times.size, len(self.pieces)
        d = d_local.reshape(n, k, 2)
        c, s = rotation(self.course(times))
        dx = c[:, None] * d[..., 0] - s[:, None] * d[..., 1]
        dy = s[:, None] * d[..., 0] + c[:, None] * d[..., 1]
        return np.asarray(np.stack([dx, dy], axis=2).ravel(), dtype=float)

    def barrier(self) -> MovingCentre | None:
        return None

    def certify(self, states: PiecewisePolynomial, time_limit: float) -> ClearanceReport:
        def local(t: FloatArray) -> FloatArray:
            return self.local(np.asarray(states(t), dtype=float)[:2], t)

        return check_moving_polygon_clearance(
            states, local, self.x, self.y, self.rest, self.geometry, self.name,
            self.clearance, time_limit,
        )  # fmt: skip

    def detours(self, t: FloatArray, line: FloatArray, line_v: FloatArray) -> tuple[Detour, ...]:
        """One detour, through ``passage`` at the time the line passes closest to the vessel
        (none without a passage)."""
        if self.passage is None:
            return ()
        k = int(np.argmin(np.hypot(*(line - self.position(t)))))
        target = self.world(np.array([[self.passage[0]], [self.passage[1]]]), t[k : k + 1])
        dx, dy = target[0, :, 0] - line[:, k]
        return ((float(t[k]), float(dx), float(dy)),)

    def winding(self, t: FloatArray, p: FloatArray) -> tuple[int, ...]:
        """floor(W / 2 pi) of the winding angle W of p(t) - o(t) about the vessel."""
        rel = p - self.position(t)
        angle = np.unwrap(np.arctan2(rel[1], rel[0]))
        return (math.floor(float(angle[-1] - angle[0]) / (2 * math.pi)),)

    def anchors(self) -> FloatArray:
        return np.zeros((2, 0))

    def outline(self) -> BaseGeometry | None:
        return None

    def sketch(self, times: FloatArray) -> Sketch:
        """The vessel's point at the times, and the polygon's outline at each (``moving``)."""
        ring = shapely.get_coordinates(getattr(self.geometry, "exterior", self.geometry)).T
        at = self.world(ring, times) if times.size else np.zeros((0, 2, ring.shape[1]))
        return Sketch(self.kind, self.name, self.clearance, self.position(times),
                      np.zeros((3, 0)), moving=tuple(at))  # fmt: skip

    def leg_distance(self, a: FloatArray, b: FloatArray) -> tuple[float, FloatArray] | None:
        return None  # it moves: the leg's samples in time measure it
