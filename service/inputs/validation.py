"""Pydantic's validation errors as a person reads them: a union's alternatives as one message
("vehicle: should be 'nerov' or an object of VehicleIn's fields; got 'nerovv'"), a body that
is not JSON as a 400 naming where it breaks, and a hint when the body was sent as a form or
with another content type than application/json."""

from __future__ import annotations

import re
from collections.abc import Sequence
from typing import Any

_FIELD = re.compile(r"^[a-z_][a-z0-9_]*$")
_SCALAR_TAGS = {"str", "int", "float", "bool", "none", "list", "dict"}
_HINT = "send the request as a JSON object with the header Content-Type: application/json"


def _is_union_tag(part: Any) -> bool:
    """Whether a loc part names a union member (pydantic's tag), not a field or an index."""
    if not isinstance(part, str):
        return False
    return part in _SCALAR_TAGS or not _FIELD.match(part)


def _alternative(error: dict[str, Any], tag: str) -> str:
    if error.get("type") == "literal_error":
        return str(error.get("msg", "")).removeprefix("Input should be ")
    if tag[:1].isupper():
        return f"an object of {tag}'s fields"
    return f"a {tag}" if tag in _SCALAR_TAGS else tag


def _merge_unions(errors: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Errors inside a union: those of the member the input was shaped like (its loc without
    the tag) or, when it was none of them, one error naming every alternative."""
    groups: dict[tuple[Any, ...], list[tuple[int, dict[str, Any]]]] = {}
    out: list[dict[str, Any]] = []
    for e in errors:
        loc = tuple(e.get("loc", ()))
        at = next((i for i, p in enumerate(loc) if i > 0 and _is_union_tag(p)), None)
        if at is None:
            out.append(e)
        else:
            groups.setdefault(loc[:at], []).append((at, e))
    for prefix, members in groups.items():
        deep = [(at, e) for at, e in members if len(e["loc"]) > at + 1]
        if len(members) == 1:  # a discriminated union: the one member the input was read as
            deep = members
        if deep:  # the input had a member's shape: that member's own errors
            out.extend({**e, "loc": (*prefix, *tuple(e["loc"])[at + 1 :])} for at, e in deep)
            continue
        alternatives = [_alternative(e, str(e["loc"][at])) for at, e in members]
        got = members[0][1].get("input")
        msg = "should be " + " or ".join(dict.fromkeys(alternatives))
        if isinstance(got, str | int | float | bool):
            msg += f"; got {got!r}"
        out.append({"loc": prefix, "msg": msg, "type": "union_error"})
    return out


def readable(
    errors: Sequence[dict[str, Any]], content_type: str
) -> tuple[int, list[dict[str, Any]], str]:
    """(status, errors, hint) for a request's validation errors: 400 for a body that is not
    JSON, else 422; the hint is empty or says how to send the body."""
    json_broken = [e for e in errors if e.get("type") == "json_invalid"]
    media = content_type.split(";")[0].strip().lower()
    not_json = bool(media) and media != "application/json" and not media.endswith("+json")
    if json_broken:
        out = []
        for e in json_broken:
            where = next((p for p in e.get("loc", ()) if isinstance(p, int)), None)
            why = (e.get("ctx") or {}).get("error", "")
            msg = "the body is not valid JSON"
            msg += f" at character {where}" if where is not None else ""
            msg += f" ({why})" if why else ""
            out.append({"loc": ("body",), "msg": msg, "type": "json_invalid"})
        return 400, out, _HINT if not_json else ""
    merged = _merge_unions(errors)
    for _ in range(8):  # a union inside a union's member (a fleet's or a plan's /plan body)
        again = _merge_unions(merged)
        if again == merged:
            break
        merged = again
    body_wrong = any(tuple(e.get("loc", ())) == ("body",) for e in merged)
    hint = ""
    if not_json or (body_wrong and not media):
        hint = f"{_HINT} (it was sent as {media or 'no content type'})"
    return 422, merged, hint
