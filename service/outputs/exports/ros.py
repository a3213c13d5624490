"""A plan as a ROS ``nav_msgs/Path`` in JSON (rosbridge's field names): ``header`` (stamp,
``frame_id``) and ``poses``, one ``geometry_msgs/PoseStamped`` per trajectory sample.

ROS's REP 103 frames are ENU (x east, y north, z up; yaw counter-clockwise from east): a
sample's position is (y, x, -depth) of the NED plane (the frame's origin, metres), and its
orientation the quaternion of yaw = pi/2 - psi about z: (0, 0, sin(yaw/2), cos(yaw/2)).
Stamps are ``start_time`` (s since the epoch) plus the sample's plan time.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any


def _stamp(t: float) -> dict[str, int]:
    sec = math.floor(t)
    nanosec = min(round((t - sec) * 1e9), 999_999_999)
    return {"sec": int(sec), "nanosec": nanosec}


def ros_path(
    plan: Mapping[str, Any], frame_id: str, start_time: float, depth: float
) -> dict[str, Any]:
    """The Path of an answer's trajectory."""
    tr = plan["trajectory"]
    poses = []
    for t, x, y, psi in zip(tr["t"], tr["x"], tr["y"], tr["psi"], strict=True):
        yaw = math.pi / 2 - psi
        poses.append(
            {
                "header": {"stamp": _stamp(start_time + t), "frame_id": frame_id},
                "pose": {
                    "position": {"x": y, "y": x, "z": -depth},
                    "orientation": {
                        "x": 0.0, "y": 0.0, "z": math.sin(yaw / 2), "w": math.cos(yaw / 2)
                    },
                },
            }
        )  # fmt: skip
    return {"header": {"stamp": _stamp(start_time), "frame_id": frame_id}, "poses": poses}
