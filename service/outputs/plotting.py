"""Pictures of a plan: the paths among the obstacles, the inputs and the tracking error.

:func:`render_plan` draws a ``/plan`` request and its response with matplotlib's object API
(``matplotlib.figure.Figure`` on the Agg canvas): no pyplot, so no global figure state, and safe
to call in a worker process. What is drawn of an obstacle is
its kind's own :meth:`~solvers.obstacles.base.Obstacle.sketch` of the planner's obstacle
(:func:`service.inputs.problems.obstacles_of`): the centre from its motion laws (the allow-list
parser; nothing is executed) or its track's interpolant, whose samples are drawn as dots.

As in the paper's figures, the positions at four marked times (T/4, T/2, 3T/4, T: 2.5, 5, 7.5
and 10 s for its 10 s horizon) are drawn with one marker per time, for the vehicle and for each
obstacle, whose keep-out circle (radius = clearance) is drawn around it at those times.

A request with a water current gets its field drawn (a forecast's as the plan's own spline,
its land filled) beneath the paths as arrows on a coarse
grid over the panel (at t = 0; an unsteady field says so), scaled so that the fastest arrow is
most of a grid cell, with a key arrow labelled in m/s. :func:`current_samples` evaluates the
field on a grid (the live page's arrows come from it too, through POST /current).
"""

from __future__ import annotations

import io
from collections.abc import Mapping, Sequence
from typing import Any, Literal

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import Circle
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import CubicSpline

from schemas.plan import DEFAULT_UNCERTAINTY_FACTOR, ObstacleIn, PlanRequest
from service.forecasts.pictures import forecast_of, is_forecast
from service.inputs.colregs import rule_keep_outs
from service.inputs.problems import obstacle_motion, obstacles_of
from service.inputs.zones import zones_of
from solvers.model.current import WaterCurrent, compile_current, flowing
from solvers.obstacles import Sketch

FloatArray = NDArray[np.float64]
Format = Literal["png", "svg"]
FORMATS: tuple[Format, ...] = ("png", "svg")
MEDIA_TYPES: dict[str, str] = {"png": "image/png", "svg": "image/svg+xml"}

#: Fractions of the horizon at which positions are marked (the paper's 2.5, 5, 7.5, 10 s).
MARK_FRACTIONS = (0.25, 0.5, 0.75, 1.0)
MARKERS = ("o", "s", "^", "D")
#: Samples of each obstacle path: fine enough for a 100 rad/s circle over 10 s to look round.
OBSTACLE_SAMPLES = 8001
_VEHICLE_COLOR = "#1f3b73"
_CURRENT_COLOR = "#3a7fb8"
#: Arrows of the current along the longer side of the path panel.
CURRENT_ARROWS = 16
#: The fastest arrow's length as a fraction of a grid cell.
ARROW_FILL = 0.85
_OBSTACLE_COLORS = (
    "#d62728",
    "#2ca02c",
    "#ff7f0e",
    "#9467bd",
    "#8c564b",
    "#e377c2",
    "#17becf",
    "#bcbd22",
)


def plan_horizon(request: Mapping[str, Any], plan: Mapping[str, Any]) -> float:
    """T (s) of a plan: the answer's (the chosen one of a free arrival time), else the
    request's number."""
    chosen = plan.get("horizon")
    return float(chosen if chosen is not None else request["horizon"])


def mark_times(horizon: float) -> list[float]:
    """The marked times T/4, T/2, 3T/4, T."""
    return [f * horizon for f in MARK_FRACTIONS]


def interpolate(t: Sequence[float], values: Sequence[float], at: FloatArray) -> FloatArray:
    """A sampled series at other times: a cubic spline through the samples (exact at them)."""
    ts = np.asarray(t, dtype=float)
    vs = np.asarray(values, dtype=float)
    if ts.size >= 4:
        return np.asarray(CubicSpline(ts, vs)(at), dtype=float)
    return np.asarray(np.interp(at, ts, vs), dtype=float)


def obstacle_sketches(
    obstacles: Sequence[Mapping[str, Any]],
    times: FloatArray,
    factor: float = DEFAULT_UNCERTAINTY_FACTOR,
) -> list[Sketch]:
    """What each obstacle (a request's, as sent or as validated) draws at ``times``: its own
    :meth:`~solvers.obstacles.base.Obstacle.sketch` (an uncertain track's radii widened by
    ``factor``, the request's options.uncertainty_factor)."""
    validated = [ObstacleIn.model_validate(dict(ob)) for ob in obstacles]
    return [ob.sketch(times) for ob in obstacles_of(validated, factor)]


def obstacle_positions(
    obstacles: Sequence[Mapping[str, Any]], times: FloatArray
) -> list[tuple[FloatArray, FloatArray]]:
    """Each obstacle's centre (x, y) at ``times``, from its motion laws or track."""
    return [(s.centres[0], s.centres[1]) for s in obstacle_sketches(obstacles, times)]


def request_current(request: Mapping[str, Any]) -> WaterCurrent | None:
    """The request's water current compiled (as sent or as validated), None in still water."""
    spec = request.get("current")
    if not spec:
        return None
    if is_forecast(spec):  # a dataset's or a grid's field, as the plan's
        return flowing(forecast_of(request)[0])
    current = compile_current(spec.get("x", 0.0), spec.get("y", 0.0))
    return flowing(current)


def current_samples(
    current: WaterCurrent, xs: ArrayLike, ys: ArrayLike, times: ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """V_c = (Vx, Vy) at the grid points (xs[i], ys[j]) at each time (m, s): two arrays of
    shape (len(times), len(ys), len(xs)) (m/s), indexed [k, j, i]; NaN where not finite."""
    t, y, x = np.meshgrid(
        np.asarray(times, dtype=float),
        np.asarray(ys, dtype=float),
        np.asarray(xs, dtype=float),
        indexing="ij",
    )
    v = current.velocity(x.ravel(), y.ravel(), t.ravel())
    v = np.where(np.isfinite(v), v, np.nan).reshape(2, *t.shape)
    return v[0], v[1]


def nice_speed(speed: float) -> float:
    """The largest 1, 2 or 5 times a power of ten not above ``speed`` (> 0), for a key arrow."""
    p = 10.0 ** np.floor(np.log10(speed))
    return float(max(m * p for m in (1.0, 2.0, 5.0) if m * p <= speed * (1 + 1e-12)))


def arrow_grid(
    x0: float, x1: float, y0: float, y1: float, n: int = CURRENT_ARROWS
) -> tuple[FloatArray, FloatArray, float]:
    """Cell centres of a grid of square-ish cells over [x0, x1] x [y0, y1], ``n`` along the
    longer side: (xs, ys, cell size), m."""
    wx, wy = x1 - x0, y1 - y0
    cell = max(wx, wy) / n
    nx, ny = max(1, round(wx / cell)), max(1, round(wy / cell))
    xs = x0 + (np.arange(nx) + 0.5) * wx / nx
    ys = y0 + (np.arange(ny) + 0.5) * wy / ny
    return xs, ys, min(wx / nx, wy / ny)


def _current_arrows(
    ax: Axes, current: WaterCurrent, view: tuple[float, float, float, float]
) -> None:
    """The field at t = 0 as arrows beneath the paths, with a key arrow in m/s."""
    xs, ys, cell = arrow_grid(*view)
    vx, vy = current_samples(current, xs, ys, [0.0])
    speed = np.hypot(vx[0], vy[0])
    fastest = float(np.nanmax(speed)) if np.any(np.isfinite(speed)) else 0.0
    if not fastest > 0:
        return
    X, Y = np.meshgrid(xs, ys)
    arrows = ax.quiver(
        X,
        Y,
        np.ma.masked_invalid(vx[0]),
        np.ma.masked_invalid(vy[0]),
        angles="xy",
        scale_units="xy",
        scale=fastest / (ARROW_FILL * cell),  # m/s per m of arrow
        color=_CURRENT_COLOR,
        alpha=0.45,
        width=0.0022,
        pivot="middle",
        zorder=1,
    )
    arrows.set_gid("current")
    key = nice_speed(fastest)
    when = "" if current.steady else " at t = 0 s"
    ax.quiverkey(
        arrows,
        0.98,
        1.025,
        key,
        f"current{when}: {key:g} m/s",
        labelpos="W",
        coordinates="axes",
        color=_CURRENT_COLOR,
        fontproperties={"size": 8},
    )


def draw_zones(ax: Axes, request: Mapping[str, Any], marks: FloatArray) -> None:
    """The request's zones (filled, with their clearance's outline), the region's boundary
    and the rules' keep-outs at the marked times, from each one's sketch; a forecast's land."""
    _forecast_land(ax, request)
    _rule_keep_outs(ax, request, marks)
    if not request.get("zones") and not request.get("region"):
        return
    req = PlanRequest.model_validate(dict(request))
    for zone in zones_of(req, set()):
        sk = zone.sketch(np.zeros(0))
        if sk.outline_only:
            for ring in sk.rings:
                ax.plot(ring[0], ring[1], color="#555555", lw=1.2, ls="-.", label="region")
            continue
        for k, (ring, hole) in enumerate(zip(sk.rings, sk.holes, strict=True)):
            ax.fill(ring[0], ring[1], color="white" if hole else "#8a8a8a",
                    alpha=1.0 if hole else 0.6, lw=0.8, edgecolor="#444444",
                    label=sk.name if k == 0 else None)  # fmt: skip


def _rule_keep_outs(ax: Axes, request: Mapping[str, Any], marks: FloatArray) -> None:
    """With options.colregs: each rule's keep-out (a polygon moving with its vessel) outlined
    at the marked times, from its sketch."""
    if not (request.get("options") or {}).get("colregs"):
        return
    req = PlanRequest.model_validate(dict(request))
    for zone in rule_keep_outs(req, obstacle_motion):
        sk = zone.sketch(marks)
        for k, ring in enumerate(sk.moving):
            ax.fill(ring[0], ring[1], facecolor="#d62728", alpha=0.08, edgecolor="#d62728",
                    lw=0.8, ls=":", label=sk.name if k == 0 else None)  # fmt: skip


def _forecast_land(ax: Axes, request: Mapping[str, Any]) -> None:
    """A forecast's land (its masked cells near the plan), filled."""
    if not is_forecast(request.get("current")):
        return
    land = forecast_of(request)[1]
    for k, poly in enumerate(getattr(land, "geoms", [land]) if land is not None else []):
        x, y = poly.exterior.xy
        ax.fill(x, y, color="#b08d57", alpha=0.7, lw=0.8, edgecolor="#6b5430",
                label="land (forecast)" if k == 0 else None)  # fmt: skip


def path_view(
    px: FloatArray, py: FloatArray, pad: float, others: list[tuple[FloatArray, FloatArray]]
) -> tuple[float, float, float, float]:
    """Axis limits: the vehicle path padded by ``pad``, grown to take in obstacle path points
    up to half its size further out (an obstacle that flies off, as case 2's first one does,
    would otherwise shrink the vehicle's path to a dot)."""
    x0, x1 = float(np.min(px)) - pad, float(np.max(px)) + pad
    y0, y1 = float(np.min(py)) - pad, float(np.max(py)) + pad
    wx, wy = x1 - x0, y1 - y0
    ox0, ox1, oy0, oy1 = x0 - 0.5 * wx, x1 + 0.5 * wx, y0 - 0.5 * wy, y1 + 0.5 * wy
    for qx, qy in others:
        inside = (qx >= ox0) & (qx <= ox1) & (qy >= oy0) & (qy <= oy1) & np.isfinite(qx + qy)
        if np.any(inside):
            x0, x1 = min(x0, float(np.min(qx[inside]))), max(x1, float(np.max(qx[inside])))
            y0, y1 = min(y0, float(np.min(qy[inside]))), max(y1, float(np.max(qy[inside])))
    return x0, x1, y0, y1


def draw_obstacles(
    ax: Axes, request: Mapping[str, Any], horizon: float
) -> tuple[list[tuple[FloatArray, FloatArray]], float]:
    """The request's obstacles over [0, ``horizon``]: each one's path, and its keep-out circle
    and marker at the marked times (once for a static one), from its sketch. Returns their
    paths (x, y) and the view's pad (the largest clearance, at least 1 m)."""
    marks = np.asarray(mark_times(horizon))
    obstacles: list[Mapping[str, Any]] = list(request.get("obstacles") or [])
    dense = np.linspace(0.0, horizon, OBSTACLE_SAMPLES)
    factor = float(
        (request.get("options") or {}).get("uncertainty_factor", DEFAULT_UNCERTAINTY_FACTOR)
    )
    sketches = obstacle_sketches(obstacles, dense, factor)
    paths = [(s.centres[0], s.centres[1]) for s in sketches]
    marked = obstacle_sketches(obstacles, marks, factor)
    at_marks = [(s.centres[0], s.centres[1]) for s in marked]
    clearances = [s.clearance for s in sketches]

    for i, ((ox, oy), (mx, my), sk) in enumerate(zip(paths, at_marks, sketches, strict=True)):
        color = _OBSTACLE_COLORS[i % len(_OBSTACLE_COLORS)]
        label = f"{sk.name} path (a = {clearances[i]:g} m)"
        static = bool(np.ptp(mx) == 0.0 and np.ptp(my) == 0.0 and marked[i].radii is None)
        ax.plot(ox, oy, color=color, lw=0.8, alpha=0.6, label=label)
        if sk.samples.shape[1]:  # a track's reported positions, as small dots on its path
            ax.plot(sk.samples[1], sk.samples[2], ".", color=color, ms=3, alpha=0.8)
        for k in range(1 if static else marks.size):
            centre, radius = (float(mx[k]), float(my[k])), marked[i].radius(k)
            ax.add_patch(
                Circle(centre, radius, fill=True, facecolor=color, alpha=0.07, edgecolor="none")
            )
            ax.add_patch(Circle(centre, radius, fill=False, edgecolor=color, ls="--", lw=0.9))
            ax.plot(
                mx[k],
                my[k],
                "X" if static else MARKERS[k],
                mfc="white",
                mec=color,
                mew=1.4,
                ms=7,
                color=color,
            )
            ax.annotate(
                "static" if static else f"{marks[k]:g} s",
                centre,
                textcoords="offset points",
                xytext=(5, -11),
                fontsize=7,
                color=color,
                clip_on=True,
            )
    return paths, max([1.0, *clearances])


def finish_path_panel(
    fig: Figure, ax: Axes, request: Mapping[str, Any], view: tuple[float, float, float, float]
) -> None:
    """The path panel's frame once its contents are drawn: ``view`` (x0, x1, y0, y1) grown on
    its shorter side so that equal scales fill the panel's box, the request's current beneath
    as arrows over it, the axes' labels (a chart's NED plane and origin), grid and legend."""
    x0, x1, y0, y1 = view
    box = ax.get_position()
    if box.height > 0:
        width, height = fig.get_size_inches()
        want = (box.width * width) / (box.height * height)  # x span / y span
        if (x1 - x0) / (y1 - y0) < want:
            grow = 0.5 * ((y1 - y0) * want - (x1 - x0))
            x0, x1 = x0 - grow, x1 + grow
        else:
            grow = 0.5 * ((x1 - x0) / want - (y1 - y0))
            y0, y1 = y0 - grow, y1 + grow
    current = request_current(request)
    if current is not None:
        _current_arrows(ax, current, (x0, x1, y0, y1))
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal", adjustable="box")
    frame = request.get("frame")
    if frame:  # the NED plane at the origin
        ax.set_xlabel("x north (m)")
        ax.set_ylabel("y east (m)")
        o = frame["origin"]
        ax.set_title(f"origin {o['lat']:.6f}, {o['lon']:.6f} (WGS84)", fontsize=9)
    else:
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
    ax.grid(True, lw=0.3, alpha=0.5)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, borderaxespad=0.0)


def _path_panel(fig: Figure, ax: Axes, request: Mapping[str, Any], plan: Mapping[str, Any]) -> None:
    traj = plan["trajectory"]
    horizon = plan_horizon(request, plan)
    marks = np.asarray(mark_times(horizon))
    paths, pad = draw_obstacles(ax, request, horizon)
    px, py = np.asarray(traj["x"], dtype=float), np.asarray(traj["y"], dtype=float)
    vx, vy = interpolate(traj["t"], traj["x"], marks), interpolate(traj["t"], traj["y"], marks)
    ax.plot(px, py, color=_VEHICLE_COLOR, lw=2.0, label="vehicle path", zorder=5)
    for k in range(marks.size):
        ax.plot(
            vx[k],
            vy[k],
            MARKERS[k],
            color=_VEHICLE_COLOR,
            ms=7,
            zorder=6,
            label=f"t = {marks[k]:g} s",
        )
        ax.annotate(
            f"{marks[k]:g} s",
            (float(vx[k]), float(vy[k])),
            textcoords="offset points",
            xytext=(6, 5),
            fontsize=8,
            color=_VEHICLE_COLOR,
            zorder=7,
        )
    draw_zones(ax, request, marks)
    start, goal = request["start"], request["goal"]
    ax.plot(start["x"], start["y"], "*", color="black", ms=11, zorder=7, label="start / goal")
    ax.plot(goal["x"], goal["y"], "*", color="black", ms=11, zorder=7)
    finish_path_panel(fig, ax, request, path_view(px, py, pad, paths))


def _controls_panel(ax: Axes, request: Mapping[str, Any], plan: Mapping[str, Any]) -> None:
    controls = plan["controls"]
    t = controls["t"]
    limits = request.get("limits") or {}
    for key, unit, color in (("X", "N", "#1f77b4"), ("Y", "N", "#ff7f0e"), ("Z", "N m", "#2ca02c")):
        ax.plot(t, controls[key], color=color, lw=1.3, label=f"{key} ({unit})")
        bound = limits.get(key)
        if bound is not None:
            ax.axhline(float(bound), color=color, ls=":", lw=0.9, label=f"|{key}| bound")
            ax.axhline(-float(bound), color=color, ls=":", lw=0.9)
    for m in mark_times(plan_horizon(request, plan)):
        ax.axvline(m, color="grey", lw=0.5, alpha=0.5)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("input")
    ax.set_title("control inputs", fontsize=10)
    ax.grid(True, lw=0.3, alpha=0.5)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, borderaxespad=0.0)


def tracking_error(plan: Mapping[str, Any]) -> tuple[FloatArray, FloatArray]:
    """The tracking block's times and its position error against the plan (m)."""
    tr, traj = plan["tracking"], plan["trajectory"]
    t = np.asarray(tr["t"], dtype=float)
    ex = np.asarray(tr["x"], dtype=float) - interpolate(traj["t"], traj["x"], t)
    ey = np.asarray(tr["y"], dtype=float) - interpolate(traj["t"], traj["y"], t)
    return t, np.hypot(ex, ey)


def _tracking_panel(ax: Axes, plan: Mapping[str, Any]) -> None:
    tr = plan["tracking"]
    t, err = tracking_error(plan)
    rms, peak = tr.get("rms_position_error"), tr.get("max_position_error")
    label = "position error"
    if rms is not None and peak is not None:
        label += f" (rms {rms:.3g} m, max {peak:.3g} m)"
    ax.plot(t, err, color="#9467bd", lw=1.2, label=label)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("error (m)")
    ref = tr.get("reference", "smooth")
    ax.set_title(f"Slotine-Li tracking of the plan ({ref} reference)", fontsize=10)
    ax.grid(True, lw=0.3, alpha=0.5)
    ax.legend(loc="upper left", fontsize=8)


def title(plan: Mapping[str, Any]) -> str:
    energy = plan.get("energy") or {}
    parts = [f"{plan.get('status', '?')} ({plan.get('method', '?')})"]
    if energy.get("objective") is not None:
        parts.append(f"objective {energy['objective']:.4g} N²s")
    if energy.get("paper_work") is not None:
        parts.append(f"paper_work (eq. 31) {energy['paper_work']:.4g} J")
    return ",  ".join(parts)


def render_plan(request: Mapping[str, Any], plan: Mapping[str, Any], fmt: Format = "png") -> bytes:
    """The plan drawn as PNG or SVG bytes.

    ``request`` is the ``/plan`` request body (as sent or as validated: obstacle laws as text or
    numbers), ``plan`` the ``/plan`` response body. Panels: the paths with keep-out circles at
    the marked times; X, Y, Z against time; the tracking position error when ``plan`` has a
    ``tracking`` block.
    """
    if fmt not in FORMATS:
        raise ValueError(f"format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    has_tracking = plan.get("tracking") is not None
    ratios = [3.0, 1.2] + ([1.0] if has_tracking else [])
    fig = Figure(figsize=(10.0, 7.5 + (2.2 if has_tracking else 0.0)), dpi=100)
    axes = fig.subplots(len(ratios), 1, gridspec_kw={"height_ratios": ratios})
    fig.subplots_adjust(left=0.08, right=0.72, top=0.94, bottom=0.06, hspace=0.35)
    _path_panel(fig, axes[0], request, plan)
    _controls_panel(axes[1], request, plan)
    if has_tracking:
        _tracking_panel(axes[2], plan)
    fig.suptitle(title(plan), fontsize=11)
    buf = io.BytesIO()
    metadata = {"Software": None} if fmt == "png" else {"Date": None}
    fig.savefig(buf, format=fmt, metadata=metadata)
    return buf.getvalue()


__all__ = [
    "FORMATS",
    "MEDIA_TYPES",
    "current_samples",
    "draw_obstacles",
    "draw_zones",
    "finish_path_panel",
    "mark_times",
    "obstacle_positions",
    "obstacle_sketches",
    "path_view",
    "render_plan",
    "request_current",
]
