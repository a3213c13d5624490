"""Resuming a WS /replan session after its connection dropped: on the same replica (its own
records), and on another replica of a shared PostgreSQL store (skipped where PostgreSQL is
not installed). The resumed session answers its last answer, then takes updates on."""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from tests.service.test_replan_ws import (
    ReplanServer,
    assert_plan_from,
    open_session,
    receive,
    start,
    state_at,
)


@pytest.fixture
def servers() -> Iterator[list[ReplanServer]]:
    made: list[ReplanServer] = []
    yield made
    for server in made:
        server.stop()


def _session_with_one_update(server: ReplanServer) -> tuple[str, dict[str, Any]]:
    """A session opened on ``server``, one update answered, then the connection dropped:
    (its id, its last answer)."""
    with open_session(server) as ws:
        first = start(ws)
        assert len(first["session"]) == 32
        state = state_at(first, 1.0)
        ws.send(json.dumps({"type": "update", "t": 1.0, "state": state}))
        last = receive(ws)
        assert last["seq"] == 1
    time.sleep(0.5)  # its record is written beside the session
    return str(first["session"]), last


def _resume_and_go_on(server: ReplanServer, session: str, last: dict[str, Any]) -> None:
    with open_session(server, "team-b") as ws:  # another key resumes nothing
        ws.send(json.dumps({"type": "resume", "session": session}))
        refused = receive(ws)
        assert refused["type"] == "error" and f"no session {session!r}" in refused["detail"]
    with open_session(server) as ws:
        ws.send(json.dumps({"type": "resume", "session": session}))
        resumed = receive(ws)
        assert resumed["type"] == "resumed" and resumed["session"] == session, resumed
        assert resumed["seq"] == 1 and resumed["t0"] == 1.0
        assert resumed["last"]["trajectory"] == last["trajectory"]
        plan = last if last["status"] == "optimal" else resumed["last"]
        state = state_at(plan, 2.0) if plan["trajectory"]["t"] else None
        assert state is not None, last["message"]
        ws.send(json.dumps({"type": "update", "t": 0.5, "state": state}))
        early = receive(ws)  # before the resumed session's last update: refused
        assert early["type"] == "error" and "t: expected t >= 1 s" in early["detail"]
        ws.send(json.dumps({"type": "update", "t": 2.0, "state": state}))
        answer = receive(ws)
        assert answer["type"] == "plan" and answer["seq"] == 2, answer
        if answer["status"] == "optimal":
            assert_plan_from(answer, 2.0, state)


def test_resume_on_the_same_replica(servers: list[ReplanServer], tmp_path: Path) -> None:
    server = ReplanServer(tmp_path)
    servers.append(server)
    session, last = _session_with_one_update(server)
    _resume_and_go_on(server, session, last)


def test_resume_on_another_replica(
    servers: list[ReplanServer], tmp_path: Path, pg_url: str
) -> None:
    (tmp_path / "one").mkdir()
    (tmp_path / "two").mkdir()
    one = ReplanServer(tmp_path / "one", AUVPLAN_DATABASE_URL=pg_url)
    servers.append(one)
    two = ReplanServer(tmp_path / "two", AUVPLAN_DATABASE_URL=pg_url)
    servers.append(two)
    session, last = _session_with_one_update(one)
    one.stop()  # its replica is gone
    _resume_and_go_on(two, session, last)
