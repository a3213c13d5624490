"""The ``QGC WPL 110`` text format (mavlink.io, "Mission Plain-Text File Format"): one item a
line, tab-separated: index, current, frame, command, param1..4, latitude, longitude,
altitude, autocontinue. Item 0 is home (MAVProxy, Mission Planner and pymavlink's
``MAVWPLoader`` read it so)."""

from __future__ import annotations

from collections.abc import Sequence

from service.outputs.exports.mission import Item

HEADER = "QGC WPL 110"


def _number(value: float) -> str:
    return repr(float(value))


def wpl_text(home: Item, items: Sequence[Item]) -> str:
    """The file: the header, home as item 0 (current), then ``items``."""
    lines = [HEADER]
    for index, item in enumerate([home, *items]):
        fields = [
            str(index),
            "1" if index == 0 else "0",
            str(item.frame),
            str(item.command),
            *(_number(p) for p in item.params),
            _number(item.lat),
            _number(item.lon),
            _number(item.alt),
            "1",
        ]
        lines.append("\t".join(fields))
    return "\n".join(lines) + "\n"
