"""Errors as application/problem+json (RFC 9457): type, title, status, detail (+ errors)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from service.inputs.validation import readable
from solvers.model.problem import ProblemError

PROBLEM_JSON = "application/problem+json"
_TITLES = {
    400: "Bad request",
    404: "Not found",
    405: "Method not allowed",
    413: "Request body too large",
    415: "Unsupported media type",
    422: "Unprocessable request",
    500: "Internal server error",
    503: "Service busy",
}


class ServiceBusy(Exception):
    """Every worker is busy and the queue is full."""

    def __init__(self, retry_after: int) -> None:
        super().__init__("all solver workers are busy")
        self.retry_after = retry_after


def problem_response(
    status: int,
    detail: str,
    *,
    type_: str = "about:blank",
    extra: dict[str, Any] | None = None,
    headers: Mapping[str, str] | None = None,
) -> JSONResponse:
    body: dict[str, Any] = {
        "type": type_,
        "title": _TITLES.get(status, "Error"),
        "status": status,
        "detail": detail,
    }
    if extra:
        body.update(extra)
    return JSONResponse(
        body, status_code=status, media_type=PROBLEM_JSON, headers=dict(headers or {})
    )


#: The OpenAPI schema of every error body (RFC 9457 members, plus ``errors`` where useful).
PROBLEM_SCHEMA: dict[str, Any] = {
    "title": "Problem",
    "type": "object",
    "description": "problem details (RFC 9457)",
    "required": ["type", "title", "status", "detail"],
    "properties": {
        "type": {"type": "string", "description": "a URI reference naming the kind of problem"},
        "title": {"type": "string"},
        "status": {"type": "integer", "minimum": 400, "maximum": 599},
        "detail": {"type": "string", "description": "what went wrong, for a person"},
        "errors": {
            "type": "array",
            "description": "one entry per field at fault (422)",
            "items": {
                "type": "object",
                "required": ["loc", "msg", "type"],
                "properties": {
                    "loc": {"type": "string", "description": "the field, e.g. obstacles[0].x"},
                    "msg": {"type": "string"},
                    "type": {"type": "string"},
                },
            },
        },
    },
}
_STANDARD_ERRORS = {
    "400": "a body that cannot be read as JSON at all (e.g. a number too long to parse)",
    "413": "request body too large",
    "422": "invalid input (application/problem+json naming the fields)",
}


def document_problems(schema: dict[str, Any]) -> dict[str, Any]:
    """Make an OpenAPI schema say what the service sends on errors: application/problem+json
    with :data:`PROBLEM_SCHEMA` for every 4xx and 5xx, 400 and 413 for every operation with a
    body, and Retry-After on 503 (FastAPI documents its own JSON error body otherwise)."""
    ref = {"$ref": "#/components/schemas/Problem"}
    for operations in schema.get("paths", {}).values():
        for operation in operations.values():
            responses: dict[str, Any] = operation.setdefault("responses", {})
            if "requestBody" in operation:
                for code in ("400", "413", "422"):
                    responses.setdefault(code, {"description": _STANDARD_ERRORS[code]})
            for code, response in responses.items():
                if code[0] in "45":
                    response["content"] = {PROBLEM_JSON: {"schema": ref}}
                if code == "503":
                    response.setdefault("headers", {})["Retry-After"] = {
                        "description": "seconds after which to try again",
                        "required": True,
                        "schema": {"type": "integer", "minimum": 1},
                    }
    components = schema.setdefault("components", {}).setdefault("schemas", {})
    for unused in ("HTTPValidationError", "ValidationError"):
        components.pop(unused, None)
    components["Problem"] = PROBLEM_SCHEMA
    return schema


def _loc(loc: tuple[Any, ...] | list[Any]) -> str:
    parts = [str(p) for p in loc if p != "body"]
    out = ""
    for p in parts:
        out += f"[{p}]" if p.isdigit() else (f".{p}" if out else p)
    return out or "body"


def _clean(msg: str) -> str:
    return msg.removeprefix("Value error, ")


async def store_unavailable(_: Request, exc: Exception) -> JSONResponse:
    """503 for a store that cannot be reached (installed for it by ``service.main``)."""
    return problem_response(
        503,
        f"the store cannot be reached now ({exc}); jobs and models are kept there, retry "
        "later (POST /plan does not need it)",
        type_="/problems/store-unavailable",
        extra={"title": "Store unavailable"},
        headers={"Retry-After": "5"},
    )


def install(app: FastAPI) -> None:
    """Register the handlers that turn every error into problem+json."""

    @app.exception_handler(RequestValidationError)
    async def _validation(request: Request, exc: RequestValidationError) -> JSONResponse:
        status, found, hint = readable(exc.errors(), request.headers.get("content-type", ""))
        errors = [
            {
                "loc": _loc(e.get("loc", ())),
                "msg": _clean(str(e.get("msg", ""))),
                "type": str(e.get("type", "")),
            }
            for e in found
        ]
        detail = "; ".join(f"{e['loc']}: {e['msg']}" for e in errors[:5])
        if len(errors) > 5:
            detail += f"; and {len(errors) - 5} more"
        if hint:
            detail += f"; {hint}"
        type_ = "/problems/invalid-json" if status == 400 else "/problems/invalid-request"
        return problem_response(status, detail, type_=type_, extra={"errors": errors})

    @app.exception_handler(ProblemError)
    async def _problem(_: Request, exc: ProblemError) -> JSONResponse:
        loc = _loc(exc.loc)
        # a subclass may name its own problem type and add details (e.g. the limit exceeded)
        type_: str = getattr(exc, "problem_type", "/problems/unplannable")
        error: dict[str, Any] = {"loc": loc, "msg": exc.message, "type": type_.rsplit("/")[-1]}
        error.update(getattr(exc, "details", {}))
        return problem_response(
            422, f"{loc}: {exc.message}", type_=type_, extra={"errors": [error]}
        )

    @app.exception_handler(ServiceBusy)
    async def _busy(_: Request, exc: ServiceBusy) -> JSONResponse:
        return problem_response(
            503,
            "all solver workers are busy; retry later",
            type_="/problems/busy",
            headers={"Retry-After": str(exc.retry_after)},
        )

    @app.exception_handler(StarletteHTTPException)
    async def _http(_: Request, exc: StarletteHTTPException) -> JSONResponse:
        return problem_response(exc.status_code, str(exc.detail), headers=exc.headers)

    @app.exception_handler(Exception)
    async def _internal(_: Request, exc: Exception) -> JSONResponse:
        return problem_response(500, f"internal error ({type(exc).__name__})")
