"""A forecast as a plan's field: the layer at a depth, the times over the plan's horizon, the
region the plan can use, in the local frame (x north, y east, m), and the land there.

* Depth: the level itself, or the linear interpolation between the two levels around it
  (a cell is land if it is land in either).
* Time: the plan's t = 0 is ``start_time``; the times kept cover [0, T] and two more on each
  side where the file has them, so the spline in time (:mod:`solvers.model.gridded`) is not
  cut at the plan's ends.
* Space, latitude/longitude: the velocities are sampled (scipy's cubic interpolation on the
  file's own axes, land as still water) at the nodes of a regular local grid as fine as the
  file's cells, each node placed by pyproj (:class:`solvers.model.frame.Frame`), and turned
  from (east, north) into the frame's (x, y) with the meridian convergence gamma there: a
  direction of true azimuth a has grid azimuth a - gamma, so
  ``Vx = v_n cos(gamma) + u_e sin(gamma)`` and ``Vy = u_e cos(gamma) - v_n sin(gamma)``.
  Projected x/y (m, the frame's own): the file's nodes are kept as they are (no resampling).
* Land: the land cells (each a box half-way to its neighbours) as one shapely geometry in
  the local frame, the boxes' edges densified before they are mapped.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
import shapely
from numpy.typing import NDArray
from scipy.interpolate import RegularGridInterpolator
from shapely.geometry import box
from shapely.geometry.base import BaseGeometry

from service.forecasts.reader import Forecast, _iso
from solvers.model.frame import Frame
from solvers.model.gridded import Grid

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

#: Metres per degree of latitude (mean): only to size the local grid's spacing.
METRES_PER_DEGREE = 111_195.0
#: Most and fewest nodes per axis of the local grid of a latitude/longitude forecast.
MAX_NODES, MIN_NODES = 120, 6
#: Times kept beyond each end of the plan's horizon (where the file has them).
EXTRA_TIMES = 2


class FieldError(ValueError):
    """A forecast that cannot serve this plan; ``loc`` is the request field."""

    def __init__(self, loc: tuple[str, ...], message: str) -> None:
        super().__init__(message)
        self.loc = loc


@dataclass(frozen=True, eq=False)
class PlanField:
    """A forecast cut to a plan. ``grid`` the local samples; ``land`` the land there (local
    m; None without land); ``box`` (x_min, x_max, y_min, y_max) (m) of the grid."""

    grid: Grid
    land: BaseGeometry | None
    box: tuple[float, float, float, float]


def layer(fc: Forecast, depth: float | None) -> tuple[FloatArray, FloatArray, BoolArray]:
    """(u_east, v_north) (nt, nn, ne) and land (nn, ne) at ``depth`` (m)."""
    if fc.depth is None or fc.depth.size == 1:
        return fc.u_east[:, 0], fc.v_north[:, 0], fc.land[0]
    if depth is None:
        raise FieldError(
            ("current", "depth"),
            f"the forecast has {fc.depth.size} depth levels ({_levels(fc)}); give current.depth",
        )
    lo, hi = float(fc.depth[0]), float(fc.depth[-1])
    if not lo <= depth <= hi:
        raise FieldError(
            ("current", "depth"), f"{depth:g} m is outside the forecast's levels ({_levels(fc)})"
        )
    k = min(int(np.searchsorted(fc.depth, depth, side="right")) - 1, fc.depth.size - 2)
    w = (depth - fc.depth[k]) / (fc.depth[k + 1] - fc.depth[k])
    land = fc.land[k] | fc.land[k + 1] if 0 < w < 1 else fc.land[k + (w >= 1)]
    u = np.nan_to_num((1 - w) * fc.u_east[:, k] + w * fc.u_east[:, k + 1])
    v = np.nan_to_num((1 - w) * fc.v_north[:, k] + w * fc.v_north[:, k + 1])
    return u, v, land


def _levels(fc: Forecast) -> str:
    assert fc.depth is not None
    return ", ".join(f"{d:g}" for d in fc.depth) + " m"


def window(fc: Forecast, start: np.datetime64 | None, horizon: float) -> tuple[slice, FloatArray]:
    """The times' slice covering [start, start + horizon] and EXTRA_TIMES more each side,
    and those times in s from ``start`` (the file's first time when None)."""
    if fc.times is None or fc.times.size == 1:
        return slice(0, 1), np.zeros(1)
    t0 = fc.times[0] if start is None else start.astype("datetime64[ns]")
    rel = (fc.times - t0) / np.timedelta64(1, "s")
    rel = np.asarray(rel, dtype=float)
    if rel[0] > 1e-9 or rel[-1] < horizon - 1e-9:
        raise FieldError(
            ("current", "start_time"),
            f"the plan's [{_iso(t0)}, +{horizon:g} s] is not inside the forecast's time span "
            f"[{_iso(fc.times[0])}, {_iso(fc.times[-1])}]",
        )
    i0 = max(0, int(np.searchsorted(rel, 0.0, side="right")) - 1 - EXTRA_TIMES)
    i1 = min(rel.size, int(np.searchsorted(rel, horizon, side="left")) + 1 + EXTRA_TIMES)
    return slice(i0, i1), rel[i0:i1]


def plan_field(
    fc: Forecast,
    frame: Frame | None,
    depth: float | None,
    start: np.datetime64 | None,
    horizon: float,
    corners: FloatArray,
) -> PlanField:
    """The forecast cut to a plan whose points ``corners`` (2, k) (m) span the region it may
    use (grown as :func:`solvers.model.current.check_current` grows it)."""
    u, v, land = layer(fc, depth)
    times, rel = window(fc, start, horizon)
    u, v = u[times], v[times]
    lo, hi = corners.min(axis=1), corners.max(axis=1)
    pad = 0.5 * (hi - lo) + 10.0
    lo, hi = lo - pad, hi + pad
    if not fc.geographic:
        return _projected(fc, u, v, land, rel, lo, hi)
    if frame is None:
        raise FieldError(("frame",), "a forecast on latitude/longitude needs the request's frame")
    return _geographic(fc, frame, u, v, land, rel, lo, hi)


def _index_window(axis: FloatArray, lo: float, hi: float) -> slice:
    """Indices of ``axis`` covering [lo, hi] and two nodes beyond (as far as it goes)."""
    i0 = max(0, int(np.searchsorted(axis, lo, side="right")) - 3)
    i1 = min(axis.size, int(np.searchsorted(axis, hi, side="left")) + 3)
    if i1 - i0 < 4:  # a cubic spline needs four nodes
        i0, i1 = max(0, min(i0, axis.size - 4)), min(axis.size, max(i1, 4))
    return slice(i0, i1)


def _projected(
    fc: Forecast,
    u: FloatArray,
    v: FloatArray,
    land: BoolArray,
    rel: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
) -> PlanField:
    sn, se = _index_window(fc.north, lo[0], hi[0]), _index_window(fc.east, lo[1], hi[1])
    xs, ys = fc.north[sn], fc.east[se]
    vx = np.nan_to_num(np.moveaxis(v[:, sn, se], 0, -1))  # north is the frame's x
    vy = np.nan_to_num(np.moveaxis(u[:, sn, se], 0, -1))
    cells = _cells(fc.north, fc.east, land, sn, se)
    step = float(min(np.min(np.diff(fc.north)), np.min(np.diff(fc.east))))
    geometry = outline(shapely.union_all(cells), step) if cells else None
    return PlanField(Grid(xs, ys, rel, vx, vy), geometry, _box(xs, ys))


def outline(cells: BaseGeometry, step: float) -> BaseGeometry:
    """Land cells' union with fewer vertices and never smaller: grown by step / 4 (mitred
    corners) and simplified by step / 8, so it covers every cell (the keep-out is on the safe
    side) without a vertex at every cell's corner."""
    grown = shapely.buffer(cells, 0.25 * step, join_style="mitre")
    simple = shapely.simplify(grown, 0.125 * step, preserve_topology=True)
    return simple if shapely.is_valid(simple) else shapely.make_valid(simple)


def _box(xs: FloatArray, ys: FloatArray) -> tuple[float, float, float, float]:
    return float(xs[0]), float(xs[-1]), float(ys[0]), float(ys[-1])


def _cells(
    north: FloatArray, east: FloatArray, land: BoolArray, sn: slice, se: slice
) -> list[BaseGeometry]:
    """Boxes (east, north order swapped to the frame's (x, y) = (north, east)) of the land
    cells in the window, each reaching half-way to its neighbours."""
    nb, eb = _bounds(north), _bounds(east)
    out: list[BaseGeometry] = []
    for j, k in np.argwhere(land[sn, se]):
        jj, kk = j + (sn.start or 0), k + (se.start or 0)
        out.append(box(nb[jj], eb[kk], nb[jj + 1], eb[kk + 1]))
    return out


def _bounds(axis: FloatArray) -> FloatArray:
    """Cell edges (n + 1,): half-way between nodes, the ends at the end nodes."""
    mid = 0.5 * (axis[1:] + axis[:-1])
    return np.concatenate([[axis[0]], mid, [axis[-1]]])


def _geographic(
    fc: Forecast,
    frame: Frame,
    u: FloatArray,
    v: FloatArray,
    land: BoolArray,
    rel: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
) -> PlanField:
    inner = _inner_box(fc, frame)
    lo = np.maximum(lo, [inner[0], inner[2]])
    hi = np.minimum(hi, [inner[1], inner[3]])
    if np.any(hi <= lo):
        raise FieldError(("current", "dataset"), "the plan's region is outside the forecast")
    lat0 = math.radians(frame.lat0)
    h = min(
        np.min(np.diff(fc.north)) * METRES_PER_DEGREE,
        np.min(np.diff(fc.east)) * METRES_PER_DEGREE * math.cos(lat0),
    )
    xs, ys = (
        np.linspace(
            lo[i], hi[i], int(np.clip(math.ceil((hi[i] - lo[i]) / h) + 1, MIN_NODES, MAX_NODES))
        )
        for i in range(2)
    )
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    lat, lon = frame.to_geo(X.ravel(), Y.ravel())
    gamma = frame.convergence(lat, lon).reshape(X.shape)
    method: Literal["cubic", "linear"] = (
        "cubic" if min(fc.north.size, fc.east.size) >= 4 else "linear"
    )
    pts = np.column_stack([lat, lon])
    shape = (*X.shape, rel.size)
    ue, vn = np.empty(shape), np.empty(shape)
    for k in range(rel.size):
        for out, values in ((ue, u[k]), (vn, v[k])):
            filled = np.asarray(np.nan_to_num(values), dtype=float)
            f = RegularGridInterpolator((fc.north, fc.east), filled, method=method)
            out[:, :, k] = f(pts).reshape(X.shape)
    c, s = np.cos(gamma)[..., None], np.sin(gamma)[..., None]
    vx, vy = vn * c + ue * s, ue * c - vn * s
    geometry = _land_local(fc, frame, land, lo, hi)
    return PlanField(Grid(xs, ys, rel, vx, vy), geometry, _box(xs, ys))


def _inner_box(fc: Forecast, frame: Frame) -> tuple[float, float, float, float]:
    """(x_min, x_max, y_min, y_max) (m) of the largest frame-aligned box inside the file's
    latitude/longitude box (its edges sampled densely)."""
    lats, lons = (
        np.linspace(fc.north[0], fc.north[-1], 200),
        np.linspace(fc.east[0], fc.east[-1], 200),
    )
    south = frame.to_local(np.full(200, fc.north[0]), lons)[0]
    north = frame.to_local(np.full(200, fc.north[-1]), lons)[0]
    west = frame.to_local(lats, np.full(200, fc.east[0]))[1]
    east = frame.to_local(lats, np.full(200, fc.east[-1]))[1]
    return float(south.max()), float(north.min()), float(west.max()), float(east.min())


def _land_local(
    fc: Forecast, frame: Frame, land: BoolArray, lo: FloatArray, hi: FloatArray
) -> BaseGeometry | None:
    """The land cells near [lo, hi] (m) as a local geometry (None without any)."""
    corners = np.array([[lo[0], lo[0], hi[0], hi[0]], [lo[1], hi[1], lo[1], hi[1]]])
    lat, lon = frame.to_geo(corners[0], corners[1])
    sn = _index_window(fc.north, float(lat.min()), float(lat.max()))
    se = _index_window(fc.east, float(lon.min()), float(lon.max()))
    cells = _cells(fc.north, fc.east, land, sn, se)
    if not cells:
        return None
    merged = shapely.union_all(cells)  # in (lat, lon)
    step = 0.25 * float(min(np.min(np.diff(fc.north)), np.min(np.diff(fc.east))))
    dense = shapely.segmentize(merged, step)

    def to_local(coords: FloatArray) -> FloatArray:
        x, y = frame.to_local(coords[:, 0], coords[:, 1])
        return np.column_stack([x, y])

    local = shapely.transform(dense, to_local)
    metres = step * 4 * METRES_PER_DEGREE * math.cos(math.radians(frame.lat0))
    return outline(local if shapely.is_valid(local) else shapely.make_valid(local), metres)
