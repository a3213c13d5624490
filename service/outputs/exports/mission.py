"""A plan's waypoints as MAVLink mission items, in ArduSub's conventions: what the
``mavlink-wpl`` and ``qgc-plan`` exports write.

* Home (item 0 of a WPL file, QGroundControl's ``plannedHomePosition``) is the start at the
  surface: ``MAV_CMD_NAV_WAYPOINT`` in ``MAV_FRAME_GLOBAL`` at altitude 0.
* Every waypoint is a ``MAV_CMD_NAV_WAYPOINT`` in ``MAV_FRAME_GLOBAL_RELATIVE_ALT`` whose
  altitude is the depth below the surface, negative (ArduSub's depth convention: the plan is
  planar, the depth is the export's ``depth`` parameter); param2 the acceptance radius (the
  tolerance), param4 the planned heading on the chart (degrees clockwise from true north).
* Before each leg a ``MAV_CMD_DO_CHANGE_SPEED`` (param1 1 = ground speed, param2 the leg's
  speed in m/s, param3 -1 = throttle unchanged): the leg's length over its planned duration,
  so the vehicle reaches each waypoint at its plan time.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from service.outputs.exports.legs import Mission
from solvers.model.frame import Frame

MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_DO_CHANGE_SPEED = 178
MAV_FRAME_GLOBAL = 0
MAV_FRAME_MISSION = 2
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3
#: DO_CHANGE_SPEED param1: ground speed.
SPEED_TYPE_GROUND = 1.0


@dataclass(frozen=True)
class Item:
    """One MISSION_ITEM: command, frame, param1..4, latitude and longitude (degrees) and
    altitude (m, relative: negative below the surface)."""

    command: int
    frame: int
    params: tuple[float, float, float, float]
    lat: float
    lon: float
    alt: float


def home_item(frame: Frame, start: tuple[float, float]) -> Item:
    """Home: the start (x, y) (m) at the surface."""
    lat, lon = frame.to_geo([start[0]], [start[1]])
    return Item(
        MAV_CMD_NAV_WAYPOINT, MAV_FRAME_GLOBAL, (0, 0, 0, 0), float(lat[0]), float(lon[0]), 0.0
    )


def mission_items(
    frame: Frame, mission: Mission, heading: np.ndarray, depth: float, tolerance: float
) -> list[Item]:
    """The waypoints and speed changes of ``mission`` (without home); ``heading`` (m,) the
    chart heading (degrees) at each waypoint, ``depth`` (m, >= 0) below the surface."""
    lat, lon = frame.to_geo(mission.p[0], mission.p[1])
    items: list[Item] = []
    for k in range(mission.t.size):
        if k > 0:
            speed = float(mission.speed[k - 1])
            items.append(
                Item(
                    MAV_CMD_DO_CHANGE_SPEED,
                    MAV_FRAME_MISSION,
                    (SPEED_TYPE_GROUND, speed, -1.0, 0.0),
                    0.0,
                    0.0,
                    0.0,
                )
            )
        items.append(
            Item(
                MAV_CMD_NAV_WAYPOINT,
                MAV_FRAME_GLOBAL_RELATIVE_ALT,
                (0.0, float(tolerance), 0.0, float(heading[k])),
                float(lat[k]),
                float(lon[k]),
                -float(depth),
            )
        )
    return items
