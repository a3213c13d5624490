"""A water current given on a grid: the earth-frame field V_c(x, y, t) of a forecast, as one
smooth interpolant every stage evaluates.

The values (Vx north, Vy east, m/s) on a rectilinear grid of the local plane (x, y in m,
strictly increasing axes) and of time (t in s from the plan's start) become a tensor-product
B-spline of degree 3 in x, y and t (none in t with one time: a steady field), fitted by
scipy's ``make_interp_spline`` one axis at a time (not-a-knot ends) and evaluated by CasADi's
``BSpline``. Two or three times are first filled in linearly to four or five (so a field of
two times stays exactly linear in time): the dynamics hold dV_c/dt, whose second derivative
the NLP's Hessian takes, and a spline of lower degree in t has none. It passes through the
grid's values, is twice continuously differentiable in space (the indirect method's costate
equations differentiate the dynamics, which hold dV_c/dx, once more), and reproduces every
polynomial of degree <= 3 exactly, so a uniform field and a linear shear are the numbers and
the formula they were written from.

The spline enters an ``SX`` graph as a call node; the dynamics' dV_c/d(x, y) and dV_c/dt are
the exact derivative splines (one degree less along their axis), each its own call node
(:meth:`GriddedCurrent.symbolic_rates`): AD through a spline's call node is several times
slower than calling its derivative spline (docs/guide/forecasts.md has the figures). So the
field enters :func:`solvers.model.vehicle.dynamics` as a formula current does: one object for
the collocation NLP, the indirect method, the re-simulation that proves the plan, the
tracking simulator, the replanning windows and the pictures. :class:`GriddedCurrent` is a
:class:`~solvers.model.current.WaterCurrent` whose sources are the grid's digest, so caches
keyed by a current (compiled dynamics, NLPs) key a grid by its content, and a worker process
receives the arrays and builds the same spline.

Beyond the grid's box the spline continues its end polynomials; the service checks the start,
goal and region against the forecast's box.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray
from scipy.interpolate import BSpline, make_interp_spline

from solvers.model.current import CurrentError, WaterCurrent
from solvers.motion.symbol import T_SYMBOL, X_SYMBOL, Y_SYMBOL

FloatArray = NDArray[np.float64]

#: Fewest points per space axis (a cubic spline needs four).
MIN_SPACE_POINTS = 4


@dataclass(frozen=True, eq=False)
class Grid:
    """A field's samples. ``x`` (nx,), ``y`` (ny,) local axes (m), ``t`` (nt,) times (s from
    the plan's start), all strictly increasing; ``vx``, ``vy`` shape (nx, ny, nt) (m/s),
    finite."""

    x: FloatArray
    y: FloatArray
    t: FloatArray
    vx: FloatArray
    vy: FloatArray

    def digest(self) -> str:
        """A hash of the samples (what identifies the field)."""
        h = hashlib.sha256()
        for a in (self.x, self.y, self.t, self.vx, self.vy):
            arr = np.ascontiguousarray(a, dtype=np.float64)
            h.update(str(arr.shape).encode())
            h.update(arr.tobytes())
        return h.hexdigest()

    @property
    def steady(self) -> bool:
        return self.t.size == 1

    def time_degree(self) -> int:
        """The spline's degree in t: 3 with >= 2 times (filled in to four or more: see
        :func:`filled_in_time`), 0 (steady) with 1."""
        return 3 if self.t.size >= 2 else 0


def filled_in_time(grid: Grid) -> Grid:
    """The grid with two or three times filled in linearly (a midpoint in each interval, and
    with two times the thirds) to at least four, so a cubic spline in t fits it; itself
    otherwise."""
    n = grid.t.size
    if n not in (2, 3):
        return grid
    per = 3 if n == 2 else 2  # sub-intervals of each interval
    t = np.concatenate(
        [
            np.linspace(a, b, per, endpoint=False)
            for a, b in zip(grid.t[:-1], grid.t[1:], strict=True)
        ]
        + [grid.t[-1:]]
    )

    def fill(v: FloatArray) -> FloatArray:
        at = np.interp(t, grid.t, np.arange(n, dtype=float))  # fractional sample index
        i = np.minimum(np.floor(at).astype(int), n - 2)
        w = at - i
        return v[:, :, i] * (1 - w) + v[:, :, i + 1] * w

    return Grid(grid.x, grid.y, t, fill(grid.vx), fill(grid.vy))


def check_grid(grid: Grid) -> None:
    """CurrentError naming the axis or array that cannot make a field."""
    for name in ("x", "y", "t"):
        axis = np.asarray(getattr(grid, name), dtype=float)
        least = 1 if name == "t" else MIN_SPACE_POINTS
        if axis.ndim != 1 or axis.size < least:
            raise CurrentError(
                f"current grid: axis {name} needs at least {least} points, got shape {axis.shape}"
            )
        if not np.all(np.isfinite(axis)):
            raise CurrentError(f"current grid: axis {name} has a value that is not finite")
        if axis.size > 1 and not np.all(np.diff(axis) > 0):
            k = int(np.argmax(~(np.diff(axis) > 0)))
            raise CurrentError(
                f"current grid: axis {name} must be strictly increasing; it goes from "
                f"{axis[k]:.9g} to {axis[k + 1]:.9g} at index {k + 1}"
            )
    shape = (grid.x.size, grid.y.size, grid.t.size)
    for name in ("vx", "vy"):
        values = np.asarray(getattr(grid, name), dtype=float)
        if values.shape != shape:
            raise CurrentError(
                f"current grid: {name} has shape {values.shape}, expected {shape} (x, y, t)"
            )
        if not np.all(np.isfinite(values)):
            i, j, k = np.argwhere(~np.isfinite(values))[0]
            raise CurrentError(
                f"current grid: {name} is not finite at x = {grid.x[i]:.6g} m, "
                f"y = {grid.y[j]:.6g} m, t = {grid.t[k]:.6g} s"
            )


def spline_coefficients(grid: Grid) -> tuple[list[FloatArray], FloatArray, list[int]]:
    """The interpolating tensor-product B-spline of the samples: (knot vectors per axis,
    coefficients (n_x, n_y[, n_t], 2), degrees). Fitted one axis at a time by scipy's
    ``make_interp_spline`` (not-a-knot ends), which is the tensor-product interpolant (the
    interpolation conditions separate by axis)."""
    grid = filled_in_time(grid)
    axes = [grid.x, grid.y] if grid.steady else [grid.x, grid.y, grid.t]
    degrees = [3, 3] if grid.steady else [3, 3, grid.time_degree()]
    values = np.stack([grid.vx, grid.vy], axis=-1)  # (nx, ny, nt, 2)
    c = values[:, :, 0] if grid.steady else values
    knots = []
    for axis, (points, k) in enumerate(zip(axes, degrees, strict=True)):
        fit = make_interp_spline(np.asarray(points, float), np.moveaxis(c, axis, 0), k=k)
        knots.append(np.asarray(fit.t, dtype=float))
        c = np.moveaxis(np.asarray(fit.c, dtype=float), 0, axis)
    return knots, c, degrees


def derivative(
    knots: list[FloatArray], c: FloatArray, degrees: list[int], axis: int
) -> tuple[list[FloatArray], FloatArray, list[int]]:
    """The B-spline of the derivative along ``axis`` (exact: a spline of one degree less)."""
    d = BSpline(knots[axis], np.moveaxis(c, axis, 0), degrees[axis]).derivative()
    n = len(d.t) - d.k - 1
    k2, g2 = list(knots), list(degrees)
    k2[axis], g2[axis] = np.asarray(d.t, dtype=float), degrees[axis] - 1
    return k2, np.moveaxis(np.asarray(d.c, dtype=float)[:n], 0, axis), g2


def bspline_function(
    name: str, knots: list[FloatArray], c: FloatArray, degrees: list[int]
) -> ca.Function:
    """``name(p[d]) -> (2,)``: CasADi's BSpline of the coefficients, wrapped so that an SX
    graph calls it (a call node) rather than inlining it."""
    flat = np.moveaxis(c, -1, 0).ravel(order="F")  # the two outputs together, first axis fastest
    inner = ca.Function.bspline(name, [k.tolist() for k in knots], flat.tolist(), list(degrees), 2)
    p = ca.MX.sym("p", len(knots))
    return ca.Function(name, [p], [inner(p)], {"never_inline": True})


def splines(grid: Grid) -> tuple[ca.Function, ...]:
    """The field's value spline and its exact derivative splines along x, y (and t):
    each ``f(p) -> (2,)`` at p = (x, y) of a steady field or (x, y, t)."""
    knots, c, degrees = spline_coefficients(grid)
    out = [bspline_function("forecast", knots, c, degrees)]
    for axis, name in enumerate(("x", "y", "t")[: len(knots)]):
        out.append(bspline_function(f"forecast_d{name}", *derivative(knots, c, degrees, axis)))
    return tuple(out)


def spline(grid: Grid) -> ca.Function:
    """The value spline (:func:`splines`' first)."""
    return splines(grid)[0]


@dataclass(frozen=True, eq=True)
class GriddedCurrent(WaterCurrent):
    """A :class:`WaterCurrent` interpolated from a :class:`Grid`; ``x`` and ``y`` read
    ``"grid <digest> Vx"`` and ``"... Vy"``, so equality and hashing are by the samples.

    Attributes
    ----------
    grid : the samples.  label : what it is, for reports ("dataset ... at 5 m").
    """

    grid: Grid = field(default=None, compare=False, repr=False)  # type: ignore[assignment]
    label: str = field(default="", compare=False)

    def __reduce__(self) -> Any:
        g = self.grid
        return _restore, (g.x, g.y, g.t, g.vx, g.vy, self.label)

    @property
    def still(self) -> bool:
        return bool(not np.any(self.grid.vx) and not np.any(self.grid.vy))

    def window(self, t: float) -> GriddedCurrent:
        """The same samples on a window's local time (mission time - t, s)."""
        if self.grid.steady or t == 0.0:
            return self
        g = self.grid
        return gridded_current(Grid(g.x, g.y, g.t - t, g.vx, g.vy), self.label)

    def box(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) (m) of the grid."""
        g = self.grid
        return float(g.x[0]), float(g.x[-1]), float(g.y[0]), float(g.y[-1])

    def symbolic_rates(self, x: ca.SX, y: ca.SX, t: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX]:
        """(V_c (2, 1), dV_c/d(x, y) (2, 2), dV_c/dt (2, 1)) at a symbolic point, each from its
        own spline (the exact derivatives), so a derivative the dynamics hold is a spline
        call, not a derivative of one (which CasADi evaluates far more slowly). Beyond the
        grid the field is its edge's (:func:`clamped`), its derivative across the edge zero."""
        fns = self._cache["splines"]
        (xc, ix), (yc, iy), (tc, it) = (
            clamped(v, a) for v, a in zip((x, y, t), self.axes(), strict=True)
        )
        p = ca.vertcat(xc, yc) if self.grid.steady else ca.vertcat(xc, yc, tc)
        rate = ca.SX.zeros(2, 1) if self.grid.steady else it * fns[3](p)
        return fns[0](p), ca.horzcat(ix * fns[1](p), iy * fns[2](p)), rate

    def axes(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        g = self.grid
        return g.x, g.y, g.t

    def velocity(self, x: Any, y: Any, t: Any) -> FloatArray:
        """V_c at points (x, y, t), broadcast to n: shape (2, n), m/s (the spline itself)."""
        xb, yb, tb = np.broadcast_arrays(
            *(np.atleast_1d(np.asarray(a, dtype=float)).ravel() for a in (x, y, t))
        )
        if xb.size == 0:
            return np.zeros((2, 0))
        f = self._cache.get("spline")
        if f is None:
            f = self._cache["spline"] = spline(self.grid)
        g = self.grid
        xb, yb, tb = (
            np.clip(v, a[0], a[-1]) for v, a in zip((xb, yb, tb), (g.x, g.y, g.t), strict=True)
        )
        pts = np.vstack([xb, yb] if g.steady else [xb, yb, tb])
        return np.asarray(f(pts), dtype=float).reshape(2, -1)


def clamped(v: ca.SX, axis: FloatArray) -> tuple[ca.SX, ca.SX]:
    """``v`` held to the grid's ``axis`` range, and 1 inside it (0 outside): the field
    beyond its grid is its edge's (a B-spline is zero beyond its knots), so a plan that
    strays out meets the nearest edge's water, continuously."""
    lo, hi = float(axis[0]), float(axis[-1])
    return ca.fmin(ca.fmax(v, lo), hi), (v >= lo) * (v <= hi)


def outside(current: GriddedCurrent, path: FloatArray) -> float | None:
    """The first time (s) a path (rows x, y, t) is beyond the grid's x or y range, or None."""
    g = current.grid
    out = (path[0] < g.x[0]) | (path[0] > g.x[-1]) | (path[1] < g.y[0]) | (path[1] > g.y[-1])
    return float(path[2][np.argmax(out)]) if np.any(out) else None


def gridded_current(grid: Grid, label: str = "") -> GriddedCurrent:
    """The field of the samples (checked; CurrentError naming what is wrong), built once per
    content in a process."""
    check_grid(grid)
    return _build(grid.digest(), grid, label)


def _restore(x: Any, y: Any, t: Any, vx: Any, vy: Any, label: str) -> GriddedCurrent:
    return gridded_current(Grid(x, y, t, vx, vy), label)


_BUILT: dict[str, GriddedCurrent] = {}


def _build(digest: str, grid: Grid, label: str) -> GriddedCurrent:
    known = _BUILT.get(digest)
    if known is not None:
        return known
    fns = splines(grid)
    f = fns[0]
    xc, yc, tc = (
        clamped(v, a)[0]
        for v, a in zip((X_SYMBOL, Y_SYMBOL, T_SYMBOL), (grid.x, grid.y, grid.t), strict=True)
    )
    expr = f(ca.vertcat(xc, yc) if grid.steady else ca.vertcat(xc, yc, tc))
    tag = f"grid {digest[:16]}"
    current = GriddedCurrent(
        f"{tag} Vx", f"{tag} Vy", expr, False, grid.steady, grid=grid, label=label
    )
    current._cache["spline"] = f
    current._cache["splines"] = fns
    if len(_BUILT) >= 32:
        _BUILT.pop(next(iter(_BUILT)))
    _BUILT[digest] = current
    return current


def hold_station_speed(damping: tuple[float, float], thrust: float | None) -> float:
    """The water speed (m/s) the vehicle can hold station against, heading into it: the
    surge u with d1 u + q1 u^2 = X_max (eq. 7's damping at the limit |X| <= X_max); inf
    without a limit."""
    d1, q1 = damping
    if thrust is None:
        return float("inf")
    if q1 == 0:
        return thrust / d1 if d1 > 0 else float("inf")
    return (-d1 + float(np.sqrt(d1 * d1 + 4 * q1 * thrust))) / (2 * q1)


def too_fast_warning(
    current: WaterCurrent | None,
    damping: tuple[float, float],
    thrust: float | None,
    path: FloatArray,
) -> str | None:
    """A warning where a gridded field along ``path`` (3, n: x, y (m), t (s)) is faster
    than the vehicle can hold station against (:func:`hold_station_speed`); None if never."""
    if not isinstance(current, GriddedCurrent) or path.shape[1] == 0:
        return None
    limit = hold_station_speed(damping, thrust)
    speed = np.hypot(*current.velocity(path[0], path[1], path[2]))
    k = int(np.argmax(speed))
    if speed[k] <= limit:
        return None
    return (
        f"current: the field reaches {speed[k]:.3g} m/s at x = {path[0, k]:.6g} m, "
        f"y = {path[1, k]:.6g} m, t = {path[2, k]:.6g} s along the plan, faster than the "
        f"{limit:.3g} m/s the vehicle can hold station against with |X| <= {thrust:g} N"
    )
