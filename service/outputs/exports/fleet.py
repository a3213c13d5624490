"""A fleet's exports: each vehicle's mission, and the whole fleet as one GeoJSON collection.

A vehicle's file is the single plan's export (:func:`service.outputs.exports.export_answer`) of
its own request with every other vehicle added as a sampled-track obstacle (the other's
answered trajectory, its separation as the clearance, continued at its end velocity after its
arrival), so its waypoint legs are checked against the other vehicles as against any moving
obstacle (a dense scan of the legs, as for every moving keep-out). ``geojson`` without a
vehicle is one FeatureCollection: every vehicle's path, waypoints, start and goal (each
feature's ``vehicle`` property names it), then the shared zones, region and obstacles once.
The autopilot formats and ``ros-path`` are one vehicle's (the ``vehicle`` query).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any

from schemas.fleet import FleetRequest
from schemas.plan import MAX_OBSTACLES
from service.outputs.exports import ExportOptions, export_answer
from solvers.model.problem import ProblemError

#: the features of one vehicle's collection that are its own (the rest are shared).
OWN_KINDS = ("path", "waypoints", "start", "goal")


def vehicle_export_request(req: FleetRequest, answer: Mapping[str, Any], i: int) -> dict[str, Any]:
    """Vehicle i's request as JSON data, the other vehicles as track obstacles."""
    own = req.vehicle_request(i).model_dump(mode="json")
    pair = req.pair_separation()
    me = req.vehicles[i].name
    others = [v for v in answer["vehicles"] if v["name"] != me]
    if len(own["obstacles"]) + len(others) > MAX_OBSTACLES:
        raise ProblemError(
            ("vehicles",),
            f"a fleet's export checks its legs against at most {MAX_OBSTACLES} obstacles and "
            f"other vehicles; this one has {len(own['obstacles'])} and {len(others)}",
        )
    for v in others:
        tr = v["plan"]["trajectory"]
        first, second = sorted((me, v["name"]))
        track = {"t": tr["t"], "x": tr["x"], "y": tr["y"], "extrapolate": "constant_velocity"}
        own["obstacles"].append(
            {
                "name": f"vehicle {v['name']}",
                "track": track,
                "clearance": pair.get((first, second), req.separation),
            }
        )
    return own


def _index(req: FleetRequest, vehicle: str) -> int:
    names = [v.name for v in req.vehicles]
    if vehicle not in names:
        raise ProblemError(("vehicle",), f"no vehicle is named {vehicle!r}; the fleet has {names}")
    return names.index(vehicle)


def export_fleet(
    request: Mapping[str, Any],
    answer: Mapping[str, Any],
    fmt: str,
    options: ExportOptions,
    vehicle: str | None,
) -> bytes:
    """A fleet request (JSON data) and its answer exported as ``fmt``: one vehicle's file, or
    (``geojson`` without ``vehicle``) the fleet's collection. ProblemError at ``vehicle`` when
    a format of one vehicle names none, or one the fleet has not."""
    req = FleetRequest.model_validate(dict(request))
    plans = {v["name"]: v["plan"] for v in answer["vehicles"]}
    if vehicle is not None:
        i = _index(req, vehicle)
        return export_answer(vehicle_export_request(req, answer, i), plans[vehicle], fmt, options)
    if fmt != "geojson":
        raise ProblemError(
            ("vehicle",), f"the {fmt} export is one vehicle's: give ?vehicle=<name> of the fleet"
        )
    features: list[dict[str, Any]] = []
    shared: list[dict[str, Any]] = []
    for i, v in enumerate(req.vehicles):
        one = vehicle_export_request(req, answer, i)
        collection = json.loads(export_answer(one, plans[v.name], fmt, options))
        for f in collection["features"]:
            props = f["properties"]
            if props.get("kind") in OWN_KINDS:
                features.append({**f, "properties": {**props, "vehicle": v.name}})
            elif i == 0 and not str(props.get("name", "")).startswith("vehicle "):
                shared.append(f)
    return json.dumps({"type": "FeatureCollection", "features": features + shared}).encode()
