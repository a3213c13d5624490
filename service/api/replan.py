"""WS /replan: live replanning sessions (service.work.replan_session), their access and limits.

The same API keys as every other route: the ``Authorization: Bearer <key>`` header of the
WebSocket handshake or, for browsers (which cannot set it), ``{"type": "auth", "key": ...}``
as the first message. A session without a valid key gets an ``error`` message and the close
code 1008 (policy violation); a key (or the anonymous service) holding
``AUVPLAN_REPLAN_SESSIONS_PER_KEY`` sessions already gets an ``error`` and 1013 (try again
later). A session takes one token of its key's request rate when it opens.
"""

from __future__ import annotations

import asyncio
import contextlib

from fastapi import APIRouter, WebSocket
from pydantic import ValidationError

from schemas.replan import AuthMessage
from service.auth import ANONYMOUS, Access, RateLimited, Unauthorized
from service.config import Settings, get_settings
from service.work.replan_session import Session, parse, validation_detail
from service.work.session_store import LocalSessions, SessionRecords
from service.work.workers import WorkerPool

router = APIRouter(tags=["replan"])

#: Close codes (RFC 6455): a policy violation (no valid key), try again later (too many).
POLICY_VIOLATION = 1008
TRY_AGAIN_LATER = 1013


def _access(ws: WebSocket) -> Access:
    access: Access | None = getattr(ws.app.state, "access", None)
    if access is None:  # an app not started through its lifespan
        settings: Settings | None = getattr(ws.app.state, "settings", None)
        access = ws.app.state.access = Access.load(settings or get_settings())
    return access


async def _refuse(ws: WebSocket, detail: str, code: int) -> None:
    with contextlib.suppress(RuntimeError):
        await ws.send_json({"type": "error", "detail": detail})
        await ws.close(code)


async def _identify(ws: WebSocket, access: Access, idle: float) -> str:
    """The caller's key id: from the handshake's Authorization header, else from a first
    ``auth`` message. Unauthorized when neither holds a valid key."""
    header = ws.headers.get("authorization")
    if header:
        return access.identify(header)
    try:
        message = await asyncio.wait_for(ws.receive_text(), idle)
    except TimeoutError:
        raise Unauthorized("an API key is required: no auth message came", False) from None
    try:
        first = parse(message)
    except ValidationError as exc:
        detail = f"expected an auth message first: {validation_detail(exc)}"
        raise Unauthorized(detail, False) from None
    if not isinstance(first, AuthMessage):
        raise Unauthorized(
            "an API key is required: send 'Authorization: Bearer <key>' with the handshake "
            'or {"type": "auth", "key": ...} as the first message',
            False,
        )
    return access.identify(f"Bearer {first.key}")


def _records(ws: WebSocket) -> SessionRecords:
    """Where sessions keep their last plans (the app's; made on first use in tests)."""
    records: SessionRecords | None = getattr(ws.app.state, "sessions", None)
    if records is None:
        records = ws.app.state.sessions = LocalSessions()
    return records


@router.websocket("/replan")
async def replan(ws: WebSocket) -> None:
    """A live replanning session: ``start`` (a /plan request and a deadline), then
    ``update`` messages (the measured state at t, what is known now), each answered within
    the deadline by ``optimal``, ``kept`` or ``no_plan``; ``close``."""
    settings: Settings = ws.app.state.settings
    pool: WorkerPool = ws.app.state.pool
    access = _access(ws)
    await ws.accept()
    owner = ANONYMOUS
    if access.enabled:
        try:
            owner = await _identify(ws, access, settings.replan_idle_timeout)
            if access.buckets.blocking:  # the shared store's buckets
                await asyncio.to_thread(access.admit, owner)
            else:
                access.admit(owner)
        except Unauthorized as exc:
            await _refuse(ws, exc.detail, POLICY_VIOLATION)
            return
        except RateLimited as exc:
            await _refuse(
                ws, f"this API key is over its rate; retry after {exc.retry_after} s",
                TRY_AGAIN_LATER,
            )  # fmt: skip
            return
    open_sessions: dict[str, int] | None = getattr(ws.app.state, "replan_sessions", None)
    if open_sessions is None:
        open_sessions = ws.app.state.replan_sessions = {}
    limit = settings.replan_sessions_per_key
    if open_sessions.get(owner, 0) >= limit:
        await _refuse(
            ws, f"this API key holds {limit} replanning sessions already (the limit)",
            TRY_AGAIN_LATER,
        )  # fmt: skip
        return
    open_sessions[owner] = open_sessions.get(owner, 0) + 1
    try:
        await Session(ws, pool, settings, owner, _records(ws)).run()
    finally:
        open_sessions[owner] -= 1
        if not open_sessions[owner]:
            del open_sessions[owner]
