"""A plan as a GeoJSON FeatureCollection (RFC 7946: no ``crs`` member; positions [lon, lat]
in WGS84 degrees with a frame, [x, y] in the plane's metres without, as the request's zones):

* ``path``: a LineString of the trajectory's samples, with per-vertex ``t`` (s), ``speed``
  over ground (m/s) and ``heading`` (degrees on the chart; psi in rad without a frame);
* ``waypoints``: the autopilot's legs (:mod:`service.outputs.exports.legs`) with their plan
  times and speeds, when the plan has them;
* ``start`` and ``goal``: Points;
* each zone and the region: its geometry as given, with its clearance (margin);
* ``keep_out``: each moving obstacle's keep-out circle (a 64-gon about its centre, radius its
  clearance) at a few times, with ``t``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import shapely

from service.outputs.exports.legs import Mission
from solvers.model.frame import Frame
from solvers.obstacles.base import Sketch

MEDIA_TYPE = "application/geo+json"


def _positions(frame: Frame | None, x: np.ndarray, y: np.ndarray) -> list[list[float]]:
    if frame is None:
        return np.column_stack([x, y]).tolist()
    lat, lon = frame.to_geo(x, y)
    return np.column_stack([lon, lat]).tolist()


def _feature(geometry: dict[str, Any], **properties: Any) -> dict[str, Any]:
    return {"type": "Feature", "geometry": geometry, "properties": properties}


def _point(frame: Frame | None, state: Mapping[str, Any], kind: str) -> dict[str, Any]:
    (pos,) = _positions(frame, np.array([state["x"]]), np.array([state["y"]]))
    return _feature({"type": "Point", "coordinates": pos}, kind=kind)


def _keep_outs(frame: Frame | None, sketches: Sequence[Sketch], times: np.ndarray) -> list[Any]:
    out = []
    for sk in sketches:
        if sk.centres.shape[1] != times.size:
            continue  # a static zone: drawn from the request's geometry
        for k, t in enumerate(times):
            if sk.moving:  # a polygon that moves (a rule's keep-out): its outline then
                xy = np.asarray(sk.moving[k], dtype=float).T
            else:
                circle = shapely.Point(sk.centres[:, k]).buffer(sk.radius(k), quad_segs=16)
                xy = shapely.get_coordinates(circle.exterior)
            ring = _positions(frame, xy[:, 0], xy[:, 1])
            out.append(
                _feature(
                    {"type": "Polygon", "coordinates": [ring]},
                    kind="keep_out",
                    name=sk.name,
                    t=float(t),
                    clearance=sk.clearance,
                    radius=sk.radius(k),
                )
            )
    return out


def feature_collection(
    request: Mapping[str, Any],
    plan: Mapping[str, Any],
    sketches: Sequence[Sketch],
    times: np.ndarray,
    mission: Mission | None,
) -> dict[str, Any]:
    """The FeatureCollection of a validated ``request`` (JSON data, positions in x, y) and
    its answer ``plan``; ``sketches`` of its obstacles at ``times`` (s)."""
    origin = (request.get("frame") or {}).get("origin")
    frame = None if origin is None else Frame(origin["lat"], origin["lon"])
    tr = plan["trajectory"]
    x, y = np.asarray(tr["x"], dtype=float), np.asarray(tr["y"], dtype=float)
    speed = np.hypot(np.asarray(tr["u"], dtype=float), np.asarray(tr["v"], dtype=float))
    turn = {"heading": tr["heading"]} if frame is not None else {"psi": tr["psi"]}
    features = [
        _feature(
            {"type": "LineString", "coordinates": _positions(frame, x, y)},
            kind="path",
            status=plan["status"],
            t=tr["t"],
            speed=speed.tolist(),
            **turn,
        ),
    ]
    if mission is not None:
        features.append(
            _feature(
                {"type": "LineString", "coordinates": _positions(frame, *mission.p)},
                kind="waypoints",
                t=mission.t.tolist(),
                leg_speed=mission.speed.tolist(),
            )
        )
    features += [_point(frame, request["start"], "start"), _point(frame, request["goal"], "goal")]
    for zone in request.get("zones") or []:
        features.append(
            _feature(zone["geometry"], kind="zone", name=zone["name"], clearance=zone["clearance"])
        )
    region = request.get("region")
    if region is not None:
        features.append(_feature(region["geometry"], kind="region", margin=region["margin"]))
    features += _keep_outs(frame, sketches, times)
    return {"type": "FeatureCollection", "features": features}
