"""The messages of ``WS /replan`` as a session reads and answers them: a client message
parsed (:func:`parse`), its errors as one line (:func:`validation_detail`), a field path as
the 422s write it (:func:`loc_text`), and the plan part of a ``no_plan`` answer."""

from __future__ import annotations

from typing import Any

from pydantic import ValidationError

from schemas.replan import CLIENT_MESSAGE, ClientMessage
from solvers.model.problem import ProblemError
from solvers.model.vehicle import INPUT_NAMES, STATE_NAMES


def loc_text(loc: tuple[Any, ...] | list[Any]) -> str:
    """A field path as the 422s write it: ``obstacles[0].x``."""
    out = ""
    for p in loc:
        p = str(p)
        out += f"[{p}]" if p.isdigit() else (f".{p}" if out else p)
    return out or "message"


def validation_detail(exc: ValidationError) -> str:
    """The errors of a client message, ``field: message`` each (at most five)."""
    parts = []
    for e in exc.errors():
        loc = list(e.get("loc", ()))
        if loc and loc[0] in ("auth", "start", "resume", "update", "close"):
            loc = loc[1:]  # the union's tag
        if loc[:1] == ["request"] and loc[1:2] in (["plan"], ["fleet"]):
            loc = [loc[0], *loc[2:]]  # a single plan's request or a fleet's
        msg = str(e.get("msg", "")).removeprefix("Value error, ")
        if e.get("type") == "json_invalid":
            msg = "the message is not valid JSON"
        elif e.get("type") in ("union_tag_invalid", "union_tag_not_found") and not loc:
            loc = ["type"]
        parts.append(f"{loc_text(loc)}: {msg}" if loc else msg)  # a message's own check
    detail = "; ".join(parts[:5])
    return detail + (f"; and {len(parts) - 5} more" if len(parts) > 5 else "")


def localise_at(part: Any, frame: Any, loc: tuple[str | int, ...]) -> None:
    """``part.localise(frame, ...)`` (a state or an obstacle of an update, on the session's
    chart) with its error as a ProblemError at ``loc``."""
    where = ".".join(str(p) for p in loc)
    try:
        part.localise(frame, where)
    except ValueError as exc:
        raise ProblemError(loc, str(exc).removeprefix(f"{where}: ")) from exc


def parse(text: str) -> ClientMessage:
    """A client message; ValidationError when it is not one."""
    return CLIENT_MESSAGE.validate_json(text)


def empty_plan() -> dict[str, Any]:
    """The plan part of a ``no_plan`` answer: nothing to follow."""
    return {
        "trajectory": {"t": [], **{n: [] for n in STATE_NAMES}},
        "controls": {"t": [], **{n: [] for n in INPUT_NAMES}},
        "energy": None,
        "clearance": [],
        "horizon": None,
    }
