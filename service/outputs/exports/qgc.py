"""QGroundControl's ``.plan`` JSON (its developer guide, "Plan File Format"): ``fileType``
"Plan", ``version`` 1, ``groundStation``, ``mission`` (version 2, firmwareType 3 = ArduPilot,
vehicleType 12 = submarine, cruise and hover speeds, ``items`` of ``SimpleItem``s, each a
MISSION_ITEM with ``params`` [param1..4, latitude, longitude, altitude], and
``plannedHomePosition`` [lat, lon, alt]), ``geoFence`` (version 2: each zone's part an
exclusion polygon, each of the region's parts an inclusion polygon and its holes exclusion
polygons; vertices [lat, lon], not closed) and empty ``rallyPoints``.

QGroundControl's polygons have no holes: a zone's holes (water inside an exclusion area) are
left out of its fence polygon, which is then larger than the zone (the fence is conservative;
the plan itself keeps out of the zone as given).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from service.outputs.exports.mission import MAV_CMD_NAV_WAYPOINT, Item

MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_TYPE_SUBMARINE = 12


def _param(value: float) -> float | None:
    return None if math.isnan(value) else float(value)


def simple_item(item: Item, jump_id: int) -> dict[str, Any]:
    out: dict[str, Any] = {
        "autoContinue": True,
        "command": item.command,
        "doJumpId": jump_id,
        "frame": item.frame,
        "params": [*(_param(p) for p in item.params), item.lat, item.lon, item.alt],
        "type": "SimpleItem",
    }
    if item.command == MAV_CMD_NAV_WAYPOINT:
        out.update({"AMSLAltAboveTerrain": None, "Altitude": item.alt, "AltitudeMode": 1})
    return out


def _rings(geometry: Mapping[str, Any]) -> list[list[list[list[float]]]]:
    """A GeoJSON (Multi)Polygon's polygons, each its rings of [lon, lat]."""
    coords = geometry["coordinates"]
    return [coords] if geometry["type"] == "Polygon" else list(coords)


def _fence(ring: Sequence[Sequence[float]], inclusion: bool) -> dict[str, Any]:
    vertices = [[float(p[1]), float(p[0])] for p in ring[:-1]]  # [lat, lon], not closed
    return {"inclusion": inclusion, "polygon": vertices, "version": 1}


def geofence(
    zones: Sequence[Mapping[str, Any]], region: Mapping[str, Any] | None
) -> dict[str, Any]:
    """The fence of a request's ``zones`` and ``region`` (as sent: [lon, lat])."""
    polygons = [
        _fence(rings[0], inclusion=False) for zone in zones for rings in _rings(zone["geometry"])
    ]
    if region is not None:
        for rings in _rings(region["geometry"]):
            polygons.append(_fence(rings[0], inclusion=True))
            polygons.extend(_fence(hole, inclusion=False) for hole in rings[1:])
    return {"circles": [], "polygons": polygons, "version": 2}


def qgc_plan(
    home: Item,
    items: Sequence[Item],
    cruise_speed: float,
    zones: Sequence[Mapping[str, Any]],
    region: Mapping[str, Any] | None,
) -> dict[str, Any]:
    """The .plan document."""
    return {
        "fileType": "Plan",
        "version": 1,
        "groundStation": "auvplan",
        "mission": {
            "version": 2,
            "firmwareType": MAV_AUTOPILOT_ARDUPILOTMEGA,
            "vehicleType": MAV_TYPE_SUBMARINE,
            "cruiseSpeed": cruise_speed,
            "hoverSpeed": cruise_speed,
            "globalPlanAltitudeMode": 1,
            "items": [simple_item(item, k + 1) for k, item in enumerate(items)],
            "plannedHomePosition": [home.lat, home.lon, home.alt],
        },
        "geoFence": geofence(zones, region),
        "rallyPoints": {"points": [], "version": 2},
    }
