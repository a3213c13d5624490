"""Exports of a plan for the vehicle and the chart: GeoJSON, QGroundControl's .plan, the
``QGC WPL 110`` text, and a ROS ``nav_msgs/Path`` (docs/guide/exports.md).

:func:`export_answer` turns a validated request and its answer into a file's bytes (what a
worker runs for ``GET /jobs/{id}/export/{format}``); :func:`run_export` plans first (``POST
/export/{format}``). Each format is written by its own module; the autopilot formats fly the
waypoints of :mod:`service.outputs.exports.legs`, in ArduSub's conventions (:mod:`.mission`).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from schemas.plan import PlanRequest
from service.inputs.problems import build_problem
from service.outputs.exports.geojson import MEDIA_TYPE as GEOJSON_MEDIA_TYPE
from service.outputs.exports.geojson import feature_collection
from service.outputs.exports.legs import LegsNotClear, Mission, choose_waypoints, reference
from service.outputs.exports.mission import home_item, mission_items
from service.outputs.exports.qgc import qgc_plan
from service.outputs.exports.ros import ros_path
from service.outputs.exports.wpl import wpl_text
from service.work.planning import run_plan
from solvers.model.problem import ProblemError

ExportFormat = Literal["geojson", "qgc-plan", "mavlink-wpl", "ros-path"]
FORMATS: tuple[str, ...] = ("geojson", "qgc-plan", "mavlink-wpl", "ros-path")
#: The formats an autopilot flies: they need a frame (latitude and longitude).
AUTOPILOT_FORMATS = ("qgc-plan", "mavlink-wpl")
MEDIA_TYPES = {
    "geojson": GEOJSON_MEDIA_TYPE,
    "qgc-plan": "application/json",
    "mavlink-wpl": "text/plain; charset=utf-8",
    "ros-path": "application/json",
}
FILE_NAMES = {
    "geojson": "plan.geojson",
    "qgc-plan": "plan.plan",
    "mavlink-wpl": "plan.waypoints",
    "ros-path": "path.json",
}
#: The fractions of T at which a moving obstacle's keep-out is drawn in the GeoJSON.
KEEP_OUT_FRACTIONS = (0.0, 0.25, 0.5, 0.75, 1.0)


@dataclass(frozen=True)
class ExportOptions:
    """tolerance (m): how far a leg may stray from the plan; depth (m, >= 0): below the
    surface; frame_id and start_time (s since the epoch): the ROS path's header."""

    tolerance: float = 0.5
    depth: float = 0.0
    frame_id: str = "map"
    start_time: float = 0.0


class NoMission(Exception):
    """The answer has no plan to export (or, for an autopilot, none proven clear)."""


def check_format(req: PlanRequest, fmt: str) -> None:
    """ProblemError at ``frame`` for an autopilot format without a frame."""
    if fmt in AUTOPILOT_FORMATS and req.frame is None:
        raise ProblemError(
            ("frame",),
            f"the {fmt} export needs a frame: an autopilot flies latitudes and longitudes "
            "(give frame.origin)",
        )


def run_export(payload: dict[str, Any], fmt: str, options: ExportOptions) -> bytes:
    """Plan a /plan request body, then export the answer as ``fmt``."""
    plan = run_plan(payload)
    request = PlanRequest.model_validate(payload).model_dump(mode="json")
    return export_answer(request, plan, fmt, options)


def export_answer(
    request: Mapping[str, Any], plan: Mapping[str, Any], fmt: str, options: ExportOptions
) -> bytes:
    """The file of a request (JSON data, validated) and its answer ``plan`` as ``fmt``;
    ProblemError for input that cannot be exported, NoMission without a plan."""
    req = PlanRequest.model_validate(dict(request))
    check_format(req, fmt)
    tr = plan["trajectory"]
    if len(tr["t"]) < 2:
        raise NoMission(f"the answer ({plan['status']}) has no plan to export")
    if fmt == "ros-path":
        return _dump(ros_path(plan, options.frame_id, options.start_time, options.depth))
    data = req.model_dump(mode="json")
    obstacles = build_problem(req, check=False).obstacles
    if fmt == "geojson":
        mission = _mission(tr, obstacles, options.tolerance, required=False)
        horizon = float(tr["t"][-1])
        times = np.array([f * horizon for f in KEEP_OUT_FRACTIONS])
        sketches = [ob.sketch(times) for ob in obstacles]
        return _dump(feature_collection(data, plan, sketches, times, mission))
    unproven = [c["name"] for c in plan["clearance"] if not c["satisfied"]]
    if unproven:
        raise NoMission(
            f"the plan ({plan['status']}) is not proven clear of {', '.join(unproven)}: an "
            "autopilot mission is only exported from a plan that keeps every clearance"
        )
    mission = _mission(tr, obstacles, options.tolerance, required=True)
    assert mission is not None and req.frame is not None
    frame = req.frame.frame()
    heading = np.interp(mission.t, tr["t"], np.unwrap(np.radians(tr["heading"])))
    items = mission_items(
        frame, mission, np.mod(np.degrees(heading), 360.0), options.depth, options.tolerance
    )
    home = home_item(frame, (float(mission.p[0, 0]), float(mission.p[1, 0])))
    if fmt == "mavlink-wpl":
        return wpl_text(home, items).encode()
    cruise = float(np.mean(mission.speed)) if mission.speed.size else 0.0
    return _dump(qgc_plan(home, items, cruise, data.get("zones") or [], data.get("region")))


def _mission(
    tr: Mapping[str, Any], obstacles: Any, tolerance: float, *, required: bool
) -> Mission | None:
    try:
        return choose_waypoints(reference(tr), obstacles, tolerance)
    except LegsNotClear as exc:
        if required:
            raise ProblemError(("tolerance",), str(exc)) from exc
        return None


def _dump(document: Any) -> bytes:
    return json.dumps(document, allow_nan=False).encode()
