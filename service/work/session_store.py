"""The last plan of each ``WS /replan`` session, so that a client whose connection dropped can
reconnect (through the proxy, maybe to another replica) and resume it with ``resume``.

A session runs on the replica it opened on; after its start and after every answer it writes
its record: the session's request as it stands (the last obstacles and goal), its deadline,
step mesh and keep margin, the last answer's ``seq`` and ``t0``, and that answer. Resuming
plans the request again (the session's NLP built on the new replica), answers ``resumed``
with the last answer, and takes updates from its ``t0`` on.

Records are this replica's (:class:`LocalSessions`, the most recent ``LOCAL_LIMIT``) or, with
a shared store, every replica's (:class:`PgSessions`, kept ``KEEP_HOURS`` after their last
write). A record is its owner's: another API key resumes nothing.
"""

from __future__ import annotations

import json
import logging
from collections import OrderedDict
from typing import Any, Protocol

from psycopg_pool import ConnectionPool

from schemas.fleet import FleetRequest
from schemas.plan import PlanRequest
from schemas.replan import StartMessage
from service.outputs.responses import to_json
from service.work.jobs.records import canonical

log = logging.getLogger("service.work.replan")

LOCAL_LIMIT = 1000
KEEP_HOURS = 24


class SessionRecords(Protocol):
    def save(self, session_id: str, owner: str, record: dict[str, Any]) -> None: ...

    def load(self, session_id: str, owner: str) -> dict[str, Any] | None:
        """The record of ``owner``'s session; None if there is none (or another's)."""
        ...


class LocalSessions:
    """The records of this replica's sessions."""

    def __init__(self) -> None:
        self._records: OrderedDict[str, tuple[str, int, str]] = OrderedDict()

    def save(self, session_id: str, owner: str, record: dict[str, Any]) -> None:
        found = self._records.get(session_id)
        if found is not None and (found[0] != owner or found[1] > record["seq"]):
            return  # another's, or a later answer's record is there already
        self._records[session_id] = (owner, int(record["seq"]), canonical(record))
        self._records.move_to_end(session_id)
        while len(self._records) > LOCAL_LIMIT:
            self._records.popitem(last=False)

    def load(self, session_id: str, owner: str) -> dict[str, Any] | None:
        found = self._records.get(session_id)
        if found is None or found[0] != owner:
            return None
        record: dict[str, Any] = json.loads(found[2])
        return record


class PgSessions:
    """The records of every replica's sessions, in the shared store (``replan_sessions``)."""

    def __init__(self, pool: ConnectionPool[Any]) -> None:
        self.pool = pool

    def save(self, session_id: str, owner: str, record: dict[str, Any]) -> None:
        with self.pool.connection() as conn, conn.transaction():
            conn.execute(
                "INSERT INTO replan_sessions (id, owner, seq, record, updated_at) "
                "VALUES (%s, %s, %s, %s, now()) ON CONFLICT (id) DO UPDATE SET "
                "seq = EXCLUDED.seq, record = EXCLUDED.record, updated_at = now() "
                "WHERE replan_sessions.owner = EXCLUDED.owner "
                "AND replan_sessions.seq <= EXCLUDED.seq",
                (session_id, owner, int(record["seq"]), canonical(record)),
            )
            conn.execute(
                "DELETE FROM replan_sessions WHERE updated_at < now() - make_interval(hours => %s)",
                (KEEP_HOURS,),
            )

    def load(self, session_id: str, owner: str) -> dict[str, Any] | None:
        with self.pool.connection() as conn:
            row = conn.execute(
                "SELECT record FROM replan_sessions WHERE id = %s AND owner = %s",
                (session_id, owner),
            ).fetchone()
        if row is None:
            return None
        record: dict[str, Any] = json.loads(row["record"])
        return record


def save_record(
    records: SessionRecords,
    session_id: str,
    owner: str,
    request: PlanRequest | FleetRequest,
    settings: dict[str, Any],
    answer: dict[str, Any],
) -> None:
    """Write a session's record (in a thread, beside the session): ``settings`` its
    deadline, step_nodes and keep_margin; ``answer`` the message just sent. Best effort:
    a record that cannot be written is logged, the session goes on."""
    try:
        record = {
            **settings,
            "request": request.model_dump(mode="json"),
            "seq": answer["seq"],
            "t0": answer["t0"],
            "last": json.loads(to_json(answer)),
        }
        records.save(session_id, owner, record)
    except Exception as exc:  # the store down: the session is not resumable until it is back
        log.warning("replan session %s: its record is not written: %s", session_id, exc)


def start_of(record: dict[str, Any]) -> StartMessage:
    """The start message that opens a session again from its record."""
    return StartMessage.model_validate(
        {
            "type": "start",
            "request": record["request"],
            "deadline": record["deadline"],
            "step_nodes": record["step_nodes"],
            "keep_margin": record["keep_margin"],
        }
    )


def resumed_message(session_id: str, record: dict[str, Any], server: str) -> dict[str, Any]:
    """The answer to ``resume``: the session's last answer, as it was sent."""
    return {
        "type": "resumed",
        "session": session_id,
        "seq": record["seq"],
        "t0": record["t0"],
        "server": server,
        "last": record["last"],
    }
