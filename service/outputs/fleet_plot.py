"""Pictures of a fleet: every vehicle's path among the shared obstacles, and every pair's
distance over time against its separation.

:func:`render_fleet` draws a fleet's ``/plan`` request and its answer
(:class:`schemas.fleet.FleetResponse`'s fields) with matplotlib's object API, as
:func:`service.outputs.plotting.render_plan` draws a single plan, and draws only what the answer
holds: each vehicle's answered trajectory (in its own colour, its name in the legend, its start
and goal marked, its position at the marked times T/4, T/2, 3T/4, T with a disk of half the
separation about it: two disks touch when the pair is at its separation), and the pairs'
figures (the closest pair's least distance and when). The shared obstacles, zones, region,
forecast land and current are drawn by the single plan's own code
(:func:`~service.outputs.plotting.draw_obstacles`, :func:`~service.outputs.plotting.draw_zones`,
:func:`~service.outputs.plotting.finish_path_panel`) from the shared fields, the plan request
of the fleet's first vehicle (:meth:`schemas.fleet.FleetRequest.vehicle_request`).

A pair's distance is |p_i(t) - p_j(t)| at the union of the two trajectories' sample times
(each interpolated linearly between its samples, held at its goal after its arrival). In the
SVG every vehicle's path is the group ``vehicle-<name>``, every pair's distance
``pair-<a>-<b>``, the separations ``separation`` and the closest pair's mark ``closest``.
"""

from __future__ import annotations

import io
import itertools
from collections.abc import Mapping
from typing import Any

import numpy as np
from matplotlib import colormaps
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import Circle

from schemas.fleet import FleetRequest
from service.outputs.plotting import (
    FORMATS,
    MARKERS,
    FloatArray,
    Format,
    draw_obstacles,
    draw_zones,
    finish_path_panel,
    mark_times,
    path_view,
)

#: The vehicles' colours (none of them an obstacle's); a larger fleet's come from a colormap.
VEHICLE_COLORS = (
    "#1f3b73",
    "#b5179e",
    "#0b7a75",
    "#8f5b00",
    "#5e3c99",
    "#3a86ff",
    "#6a994e",
    "#000000",
)

Path2D = tuple[FloatArray, FloatArray, FloatArray]


def vehicle_colors(n: int) -> list[str]:
    """``n`` distinct colours, one a vehicle."""
    if n <= len(VEHICLE_COLORS):
        return list(VEHICLE_COLORS[:n])
    cmap = colormaps["turbo"]
    return [
        "#{:02x}{:02x}{:02x}".format(*(round(255 * c) for c in cmap(f)[:3]))
        for f in np.linspace(0.05, 0.95, n)
    ]


def trajectories(answer: Mapping[str, Any]) -> dict[str, Path2D]:
    """Each vehicle's answered trajectory (t, x, y), by name in the answer's order (a vehicle
    answered without one, as when the fleet's time ran out, is left out)."""
    out: dict[str, Path2D] = {}
    for v in answer["vehicles"]:
        tr = v["plan"]["trajectory"]
        if not tr["t"]:
            continue
        out[v["name"]] = (
            np.asarray(tr["t"], dtype=float),
            np.asarray(tr["x"], dtype=float),
            np.asarray(tr["y"], dtype=float),
        )
    return out


def fleet_horizon(answer: Mapping[str, Any]) -> float:
    """The latest arrival of the fleet (s): the end of the longest answered trajectory."""
    ends = [float(t[-1]) for t, _, _ in trajectories(answer).values() if t.size]
    return max(ends, default=0.0)


def pair_distances(answer: Mapping[str, Any]) -> list[tuple[str, str, FloatArray, FloatArray]]:
    """Every pair (i before j in the answer) with its times and distances (s, m), at the union
    of their trajectories' sample times (each held at its last sample after its arrival)."""
    paths = trajectories(answer)
    out = []
    for a, b in itertools.combinations(paths, 2):
        (ta, xa, ya), (tb, xb, yb) = paths[a], paths[b]
        t = np.union1d(ta, tb)
        dx = np.interp(t, ta, xa) - np.interp(t, tb, xb)
        dy = np.interp(t, ta, ya) - np.interp(t, tb, yb)
        out.append((a, b, t, np.hypot(dx, dy)))
    return out


def _vehicles(
    ax: Axes, paths: dict[str, Path2D], colors: Mapping[str, str], separation: float, horizon: float
) -> None:
    """Each vehicle's path, start (a square) and goal (a star) in its colour, its position at
    the marked times with a disk of half the separation about it."""
    marks = np.asarray(mark_times(horizon))
    for name, (t, x, y) in paths.items():
        color = colors[name]
        (line,) = ax.plot(x, y, color=color, lw=2.0, label=name, zorder=5)
        line.set_gid(f"vehicle-{name}")
        at = np.clip(marks, float(t[0]), float(t[-1]))
        mx, my = np.interp(at, t, x), np.interp(at, t, y)
        for j in range(marks.size):
            centre = (float(mx[j]), float(my[j]))
            ax.add_patch(Circle(centre, 0.5 * separation, color=color, alpha=0.1, lw=0))
            ax.plot(*centre, MARKERS[j], color=color, ms=6, zorder=6)
        ax.plot(x[0], y[0], "s", color=color, mec="black", ms=8, zorder=7)
        ax.plot(x[-1], y[-1], "*", color=color, mec="black", ms=13, zorder=7)
    ax.plot([], [], "s", color="white", mec="black", ms=8, label="start")
    ax.plot([], [], "*", color="white", mec="black", ms=13, label="goal")
    for j, m in enumerate(marks):
        ax.plot([], [], MARKERS[j], color="grey", ms=6, label=f"t = {m:g} s")


def _paths_panel(
    fig: Figure,
    ax: Axes,
    request: Mapping[str, Any],
    answer: Mapping[str, Any],
    colors: Mapping[str, str],
) -> None:
    fleet = FleetRequest.model_validate(dict(request))
    shared = fleet.vehicle_request(0).model_dump(mode="json")
    paths = trajectories(answer)
    horizon = fleet_horizon(answer) or fleet.horizon
    obstacles, pad = draw_obstacles(ax, shared, horizon)
    _vehicles(ax, paths, colors, fleet.separation, horizon)
    draw_zones(ax, shared, np.asarray(mark_times(horizon)))
    # the view takes in every path (without any: the vehicles' starts and goals)
    ends = [p for v in fleet.vehicles for p in (v.start, v.goal)]
    xs = [x for _, x, _ in paths.values()] or [np.array([float(p.x or 0) for p in ends])]
    ys = [y for _, _, y in paths.values()] or [np.array([float(p.y or 0) for p in ends])]
    px, py = np.concatenate(xs), np.concatenate(ys)
    finish_path_panel(fig, ax, shared, path_view(px, py, max(pad, fleet.separation), obstacles))


def _distances_panel(ax: Axes, answer: Mapping[str, Any]) -> None:
    """Every pair's distance over time, the separations as horizontal lines, the closest
    pair's least distance marked where and when the answer says."""
    cycle = colormaps["tab10"]
    for k, (a, b, t, d) in enumerate(pair_distances(answer)):
        (line,) = ax.plot(t, d, color=cycle(k % 10), lw=1.2, label=f"{a}-{b}")
        line.set_gid(f"pair-{a}-{b}")
    required = sorted({float(p["required"]) for p in answer.get("pairs") or []})
    for k, sep in enumerate(required):
        rule = ax.axhline(sep, color="black", ls="--", lw=1.0,
                          label=f"separation {sep:g} m" if k < 4 else None)  # fmt: skip
        rule.set_gid("separation" if k == 0 else f"separation-{k}")
    closest = answer.get("closest")
    if closest:
        a, b = closest["vehicles"]
        proven = "proven" if closest.get("satisfied") else "not proven"
        (mark,) = ax.plot(
            closest["at_time"],
            closest["min_distance"],
            "o",
            mfc="none",
            mec="#d62728",
            mew=2.0,
            ms=11,
            zorder=6,
            label=f"closest {a}-{b}: {closest['min_distance']:.4g} m "
            f"at {closest['at_time']:.3g} s ({proven})",
        )
        mark.set_gid("closest")
    ax.set_ylim(bottom=0.0)
    horizon = fleet_horizon(answer)
    if horizon > 0:
        ax.set_xlim(0.0, horizon)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("distance (m)")
    ax.set_title("every pair's distance", fontsize=10)
    ax.grid(True, lw=0.3, alpha=0.5)
    ncol = 1 if len(ax.get_lines()) <= 14 else 2
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, ncol=ncol,
              borderaxespad=0.0)  # fmt: skip


def fleet_title(answer: Mapping[str, Any]) -> str:
    parts = [f"{answer.get('status', '?')} ({answer.get('scheme', '?')})"]
    total = answer.get("total_energy")
    if total is not None:
        parts.append(f"total energy {total:.4g} N²s")
    parts.append(f"{len(answer.get('vehicles') or [])} vehicles")
    return ",  ".join(parts)


def render_fleet(
    request: Mapping[str, Any], answer: Mapping[str, Any], fmt: Format = "png"
) -> bytes:
    """A fleet drawn as PNG or SVG bytes: the paths panel above, the pairs' distances below.

    ``request`` is the fleet's ``/plan`` body (as sent or as validated), ``answer`` its
    answer."""
    if fmt not in FORMATS:
        raise ValueError(f"format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    names = [v["name"] for v in answer["vehicles"]]
    colors = dict(zip(names, vehicle_colors(len(names)), strict=True))
    fig = Figure(figsize=(10.0, 9.0), dpi=100)
    top, bottom = fig.subplots(2, 1, gridspec_kw={"height_ratios": [3.0, 1.4]})
    fig.subplots_adjust(left=0.08, right=0.72, top=0.94, bottom=0.06, hspace=0.3)
    _paths_panel(fig, top, request, answer, colors)
    _distances_panel(bottom, answer)
    fig.suptitle(fleet_title(answer), fontsize=11)
    buf = io.BytesIO()
    metadata = {"Software": None} if fmt == "png" else {"Date": None}
    fig.savefig(buf, format=fmt, metadata=metadata)
    return buf.getvalue()


__all__ = [
    "VEHICLE_COLORS",
    "fleet_horizon",
    "pair_distances",
    "render_fleet",
    "trajectories",
    "vehicle_colors",
]
