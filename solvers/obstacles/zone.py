"""A static zone: a polygon (holes allowed, any shape) the vehicle keeps ``clearance`` from, and
the operating region, whose outside is such a zone.

**In the NLP: separating directions.** The zone is cut into triangles (shapely's constrained
Delaunay triangulation, holes respected), and dist(p, Z) = min_j dist(p, T_j), so the vehicle's
point p keeps c from the zone exactly when it keeps c from every triangle. For a triangle T
and a unit direction d(theta) = (cos theta, sin theta), d . (p - v) >= c at T's three vertices
v says that the line through p normal to d has T on one side at distance >= c: such a theta
exists exactly when dist(p, T) >= c (T is convex). So each (constraint point, triangle) gets
one variable theta and three smooth rows, exact, with no smoothing and no growing of the zone;
the triangles' vertices are the zone's parameters, the triangle count its structure, and the
thetas start from the direction from each triangle's nearest point to the initial path.

**The certificate** is :func:`solvers.certify.polygon.check_polygon_clearance`:
dist(p(t), Z) >= c proven in continuous time, rounding included.

**The indirect method** has no costate term for a zone (:meth:`Zone.barrier` is None).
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
from shapely.geometry import Polygon, box
from shapely.geometry.base import BaseGeometry

from solvers.certify.clearance import ClearanceReport, MovingCentre
from solvers.certify.polygon import check_polygon_clearance
from solvers.interpolant import PiecewisePolynomial
from solvers.model.problem import ProblemError
from solvers.obstacles.base import Detour, End, FloatArray, KeepOut, KeepOutRows, Sketch

#: vertices are snapped to this share of a zone's extent before it is cut into pieces, and the
#: pieces must cover it to this share of its area.
SNAP = 1e-9
COVER = 1e-7
#: the routes of the multi-start pass a zone this many times its clearance off (plus 0.5 m).
ROUTE_SPACING = 1.3
#: the operating region's outside, for the certificate: a square this far beyond the region.
REGION_FAR = 1e6
#: a convex piece farther than SCREEN_FACTOR clearances + SCREEN_REACH (m) from every
#: candidate path is left out of the full-mesh NLP (:meth:`Zone.screened`); measured on the
#: harbour: its full-mesh paths stay within 1 m of their coarse ones.
SCREEN_FACTOR = 2.0
SCREEN_REACH = 5.0


@dataclass(frozen=True)
class ZoneShape:
    """A zone's NLP part: convex pieces of ``sizes[j]`` vertices each.

    ``rows(pos)`` (pos (2, n)): parameters the vertices V (2, sum(sizes)) as vec(V);
    variables the directions D (2 pieces, n) as vec(D), (a_j, b_j) per piece and point;
    rows, for each piece j, d_j . (p - v) for each of its vertices v, then |d_j|^2, each over
    all the points: shape ((sum(sizes) + pieces) n, 1)."""

    sizes: tuple[int, ...]
    pointwise: bool = False

    def rows(self, pos: ca.SX) -> KeepOutRows:
        k, n = len(self.sizes), pos.shape[1]
        vertices = ca.SX.sym("V", 2, sum(self.sizes))
        d = ca.SX.sym("d", 2 * k, n)
        out, first = [], 0
        for j, size in enumerate(self.sizes):
            a, b = d[2 * j, :], d[2 * j + 1, :]
            for i in range(first, first + size):
                out.append(a * (pos[0, :] - vertices[0, i]) + b * (pos[1, :] - vertices[1, i]))
            out.append(a**2 + b**2)
            first += size
        g = ca.vec(ca.vertcat(*out).T) if out else ca.SX(0, 1)
        return KeepOutRows(ca.vec(vertices), g, ca.vec(d))


def convex_pieces(geometry: BaseGeometry) -> list[Polygon]:
    """Convex polygons whose union is the (Multi)Polygon: its constrained Delaunay triangles
    (holes respected), merged across shared edges while the union stays convex (Hertel and
    Mehlhorn's greedy rule; at most four times the fewest pieces).

    The vertices are snapped first to a grid of SNAP of the geometry's extent (a vertex a
    hair from another, 1e-192 m, made the triangulation drop pieces), and the pieces are
    checked to cover it to COVER of its area: merged pieces that do not are replaced by the
    triangles, and triangles that do not are a ZoneError."""
    x0, y0, x1, y1 = geometry.bounds
    grid = SNAP * max(x1 - x0, y1 - y0, 1.0)
    pieces: list[Polygon] = []
    for poly in getattr(geometry, "geoms", [geometry]):
        snapped = shapely.set_precision(poly, grid)
        parts = getattr(snapped, "geoms", [snapped])
        for part in parts:
            if part.geom_type != "Polygon" or part.is_empty:
                continue
            tris = [
                shapely.normalize(t) for t in shapely.constrained_delaunay_triangles(part).geoms
            ]
            merged = _merge_convex(list(tris))
            pieces.extend(merged if _covers(merged, part) else _checked(tris, part))
    return pieces


class ZoneError(ValueError):
    """A zone whose polygon cannot be cut into convex pieces."""


def _covers(pieces: list[Polygon], poly: BaseGeometry) -> bool:
    union = shapely.union_all(pieces) if pieces else Polygon()
    return bool(union.symmetric_difference(poly).area <= COVER * max(poly.area, 1e-300))


def _checked(tris: list[Polygon], poly: BaseGeometry) -> list[Polygon]:
    if not _covers(tris, poly):
        raise ZoneError("the polygon could not be cut into triangles that cover it")
    return tris


def _merge_convex(pieces: list[Polygon]) -> list[Polygon]:
    merged = True
    while merged:
        merged = False
        for i in range(len(pieces)):
            for j in range(i + 1, len(pieces)):
                if pieces[i].intersection(pieces[j]).length <= 0:
                    continue  # no shared edge
                union = shapely.simplify(pieces[i].union(pieces[j]), 0.0)
                if isinstance(union, Polygon) and _convex(union):
                    pieces[i] = union
                    del pieces[j]
                    merged = True
                    break
            if merged:
                break
    return pieces


def _convex(poly: Polygon) -> bool:
    hull = poly.convex_hull
    return bool(abs(hull.area - poly.area) <= 1e-9 * max(hull.area, 1e-300))


@dataclass(frozen=True)
class Zone:
    """A static polygon (m, valid, holes allowed) kept ``clearance`` (m) from.

    ``field`` is where the zone is in the request (errors about it point there)."""

    name: str
    geometry: BaseGeometry
    clearance: float
    field: tuple[str | int, ...] = ("zones",)
    #: the indices of the convex pieces the NLP keeps the path from (None: all of them);
    #: the certificate measures the whole zone whatever this is (:meth:`screened`)
    active: tuple[int, ...] | None = None

    kind = "zone"
    #: a zone is an area kept out of (drawn filled); the region is drawn by its edge
    outline_only = False

    # ------------------------------------------------------------------ geometry
    @cached_property
    def planning_geometry(self) -> BaseGeometry:
        """What the NLP keeps ``clearance`` from: the zone."""
        return self.geometry

    @cached_property
    def all_pieces(self) -> list[Polygon]:
        """The zone's convex pieces (:func:`convex_pieces`)."""
        return convex_pieces(self.planning_geometry)

    @cached_property
    def pieces(self) -> list[Polygon]:
        """The convex pieces in the NLP: all of them, or the ``active`` ones."""
        every = self.all_pieces
        return every if self.active is None else [every[i] for i in self.active]

    def screened(self, paths: Sequence[FloatArray]) -> Self:
        """The zone with only the pieces that can matter near these candidate paths (each
        (2, n), m) in its NLP: those within ``screen_reach`` of a path. The certificate still
        measures the whole zone, so a plan that came near a piece left out is not proven and
        the planner puts the pieces back (:func:`solvers.obstacles.base.screened`)."""
        every = self.all_pieces
        if not paths or not every:
            return self
        pts = shapely.points(np.hstack([np.asarray(p, dtype=float) for p in paths]).T)
        reach = self.screen_reach
        keep = tuple(
            j
            for j, piece in enumerate(every)
            if float(np.min(shapely.distance(piece, pts))) <= reach
        )
        if len(keep) == len(every):
            return self
        out = replace(self, active=keep)
        out.__dict__["all_pieces"] = every  # cut once: the screened copy shares the pieces
        return out

    @property
    def screen_reach(self) -> float:
        """How near a candidate path (m) a piece is kept in the NLP: SCREEN_FACTOR times the
        clearance plus SCREEN_REACH (a full-mesh path moves that little from its coarse one)."""
        return SCREEN_FACTOR * self.clearance + SCREEN_REACH

    @cached_property
    def vertices(self) -> FloatArray:
        """The pieces' vertices, piece after piece, shape (2, sum of their counts) (m)."""
        xy = [shapely.get_coordinates(p.exterior)[:-1] for p in self.pieces]
        return np.vstack(xy).T if xy else np.zeros((2, 0))

    @property
    def shape(self) -> ZoneShape:
        return ZoneShape(tuple(len(p.exterior.coords) - 1 for p in self.pieces))

    @cached_property
    def certified_geometry(self) -> BaseGeometry:
        """What the certificate measures the distance to."""
        return self.geometry

    def outline(self) -> BaseGeometry | None:
        """The area the multi-start's routes go around (the zone, ROUTE_SPACING c + 0.5 m
        wide of it)."""
        return self.geometry.buffer(ROUTE_SPACING * self.clearance + 0.5, quad_segs=2)

    # ------------------------------------------------------------------ admission
    def check(self, index: int, horizon: float, ends: Sequence[End]) -> None:
        """The zone cut into convex pieces (:func:`convex_pieces`), the start and the goal
        at least ``clearance`` from it."""
        self._check_pieces()
        self.check_ends(ends)

    def check_ends(self, ends: Sequence[End]) -> None:
        """The start and the goal at least ``clearance`` from the zone."""
        for key, state, _ in ends:
            d = float(shapely.distance(self.certified_geometry, shapely.Point(state[0], state[1])))
            if d < self.clearance:
                raise ProblemError(
                    (key,),
                    f"the {key} ({state[0]:g}, {state[1]:g}) is {self._where(d)}: "
                    f"{self.kind} {self.name!r} requires {self.clearance:g} m",
                )

    def _check_pieces(self) -> None:
        try:
            _ = self.pieces
        except ZoneError as exc:
            raise ProblemError((*self.field, "geometry"), str(exc)) from exc

    def _where(self, d: float) -> str:
        if d == 0:
            return f"inside {self.kind} {self.name!r}"
        return f"{d:.6g} m from {self.kind} {self.name!r}"

    def window(self, t: float) -> Self:
        """A static zone is the same in every window."""
        return self

    def widened(self, by: float) -> Self:
        return replace(self, clearance=self.clearance + by)

    def identity(self) -> Hashable:
        return (self.geometry.wkb, self.clearance, self.active)

    def reach(self, horizon: float) -> FloatArray:
        return np.zeros((2, 0))

    # ------------------------------------------------------------------ planning
    def distances(self, pos: FloatArray, times: FloatArray) -> FloatArray:
        pts = shapely.points(pos[0], pos[1])
        return np.asarray(shapely.distance(self.certified_geometry, pts), dtype=float)

    def keep_out(
        self, times: FloatArray, horizon: float, margin: float = 0.0, swept: bool = False
    ) -> KeepOut:
        """The pieces' vertices; every separation row >= clearance + margin, every
        direction's |d|^2 <= 1."""
        n, sizes = times.size, self.shape.sizes
        if not sizes:  # screened out entirely: no rows (the certificate measures it still)
            return KeepOut(np.zeros(0), np.zeros(0), np.zeros(0))
        lower = np.concatenate([np.r_[np.full(m, self.clearance + margin), -np.inf] for m in sizes])
        upper = np.concatenate([np.r_[np.full(m, np.inf), 1.0] for m in sizes])
        # rows as ZoneShape builds them: each (triangle, row) over all the points
        return KeepOut(self.vertices.T.ravel(), np.repeat(lower, n), np.repeat(upper, n))

    def keep_out_start(self, times: FloatArray, pos: FloatArray) -> FloatArray:
        """D (2 pieces, n) as vec: the unit direction from each piece's nearest point to the
        path's point (from its centroid where the point is inside)."""
        if not self.pieces:
            return np.zeros(0)
        tris = np.array(self.pieces, dtype=object)
        pts = shapely.points(pos[0], pos[1])
        lines = shapely.shortest_line(tris[:, None], pts[None, :])
        xy = shapely.get_coordinates(lines.ravel()).reshape(len(tris), pos.shape[1], 2, 2)
        dx, dy = xy[..., 1, 0] - xy[..., 0, 0], xy[..., 1, 1] - xy[..., 0, 1]
        cen = shapely.get_coordinates(shapely.centroid(tris))
        inside = np.hypot(dx, dy) < 1e-9
        dx = np.where(inside, pos[0][None, :] - cen[:, 0:1], dx)
        dy = np.where(inside, pos[1][None, :] - cen[:, 1:2], dy)
        norm = np.maximum(np.hypot(dx, dy), 1e-300)
        d = np.stack([dx / norm, dy / norm], axis=1).reshape(2 * len(tris), pos.shape[1])
        return np.asarray(d.T.ravel(), dtype=float)

    def barrier(self) -> MovingCentre | None:
        return None

    def certify(self, states: PiecewisePolynomial, time_limit: float) -> ClearanceReport:
        return check_polygon_clearance(
            states, self.certified_geometry, self.name, self.clearance, time_limit
        )

    def detours(self, t: FloatArray, line: FloatArray, line_v: FloatArray) -> tuple[Detour, ...]:
        return ()  # the routes of the multi-start go around zones (outline)

    def winding(self, t: FloatArray, p: FloatArray) -> tuple[int, ...]:
        """Per part of the zone: floor(W / 2 pi) of the path's winding angle about a point
        inside it."""
        out = []
        for cx, cy in self.anchors().T:
            angle = np.unwrap(np.arctan2(p[1] - cy, p[0] - cx))
            out.append(math.floor(float(angle[-1] - angle[0]) / (2 * math.pi)))
        return tuple(out)

    def anchors(self) -> FloatArray:
        """A point inside each part of the zone (shapely's representative point)."""
        parts = getattr(self.geometry, "geoms", [self.geometry])
        pts = [part.representative_point() for part in parts]
        return np.array([[q.x for q in pts], [q.y for q in pts]], dtype=float).reshape(2, -1)

    def sketch(self, times: FloatArray) -> Sketch:
        rings, holes = [], []
        for poly in getattr(self.geometry, "geoms", [self.geometry]):
            for k, ring in enumerate([poly.exterior, *poly.interiors]):
                rings.append(shapely.get_coordinates(ring).T)
                holes.append(k > 0)
        none = np.zeros((2, 0))
        return Sketch(self.kind, self.name, self.clearance, none, np.zeros((3, 0)),
                      tuple(rings), tuple(holes), outline_only=self.outline_only)  # fmt: skip

    def leg_distance(self, a: FloatArray, b: FloatArray) -> tuple[float, FloatArray] | None:
        """The leg's exact distance from the zone (the region: from its outside), -1 where it
        enters it, and the leg's nearest point."""
        leg = shapely.LineString([a, b])
        geometry = self.certified_geometry
        exact = float(shapely.distance(leg, geometry))
        if shapely.relate_pattern(leg, geometry, "T********"):
            exact = -1.0  # the leg enters the zone (or leaves the region)
        near = shapely.get_coordinates(shapely.shortest_line(leg, geometry))[0]
        return exact, np.asarray(near, dtype=float)


@dataclass(frozen=True)
class Region(Zone):
    """The operating region: the plan stays inside ``geometry`` (a Polygon or MultiPolygon,
    m), at least ``clearance`` (its margin, m, >= 0) from its boundary -- a zone whose
    polygon is the region's outside."""

    kind = "region"
    outline_only = True

    @cached_property
    def certified_geometry(self) -> BaseGeometry:
        """The outside: a square REGION_FAR beyond the region, less the region. A path that
        starts inside and is proven this far from it never leaves (it is continuous)."""
        x0, y0, x1, y1 = self.geometry.bounds
        return box(x0 - REGION_FAR, y0 - REGION_FAR, x1 + REGION_FAR, y1 + REGION_FAR).difference(
            self.geometry
        )

    @cached_property
    def planning_geometry(self) -> BaseGeometry:
        """The outside near the region: a frame as wide as the region (at least 100 m) less
        the region."""
        x0, y0, x1, y1 = self.geometry.bounds
        w = max(x1 - x0, y1 - y0, 100.0)
        return box(x0 - w, y0 - w, x1 + w, y1 + w).difference(self.geometry)

    def outline(self) -> BaseGeometry | None:
        x0, y0, x1, y1 = self.geometry.bounds
        w = max(x1 - x0, y1 - y0, 100.0)
        outside = box(x0 - w, y0 - w, x1 + w, y1 + w).difference(self.geometry)
        return outside.buffer(ROUTE_SPACING * self.clearance + 0.5, quad_segs=2)

    def check(self, index: int, horizon: float, ends: Sequence[End]) -> None:
        """The region cut into convex pieces, the start and the goal inside it, at least the
        margin from its edge."""
        self._check_pieces()
        self.check_ends(ends)

    def check_ends(self, ends: Sequence[End]) -> None:
        """The start and the goal inside the region, at least the margin from its edge."""
        for key, state, _ in ends:
            point = shapely.Point(state[0], state[1])
            if not self.geometry.covers(point):
                raise ProblemError(
                    (key,), f"the {key} ({state[0]:g}, {state[1]:g}) is outside the region"
                )
            d = float(self.geometry.boundary.distance(point))
            if d < self.clearance:
                raise ProblemError(
                    (key,),
                    f"the {key} ({state[0]:g}, {state[1]:g}) is {d:.6g} m from the region's "
                    f"edge: its margin is {self.clearance:g} m",
                )

    def winding(self, t: FloatArray, p: FloatArray) -> tuple[int, ...]:
        return ()

    def anchors(self) -> FloatArray:
        return np.zeros((2, 0))
