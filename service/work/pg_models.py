"""ICS models in the shared PostgreSQL store (``ics_models``): a model trained through one
replica is listed, described and used by every one.

A row holds the status record (id, owner, status, times, error, the request), and once the
model is ready its report (JSON text) and weights (the ``.npz`` file's bytes). Each process
that needs a model's weights (a worker solving with it) writes them once into its own data
directory and loads them from there (a ready model never changes). A training holds a lease
that its replica renews; a model found ``training`` with its lease passed was interrupted
(its replica died) and is marked failed.

One connection per process, opened on first use and again after it breaks; a store that
cannot be reached raises StoreUnavailable.
"""

from __future__ import annotations

from typing import Any

from service.work.jobs.records import canonical, loads
from service.work.pg_rows import PgRows

#: Seconds a training holds its model without renewing (renewed every third of it).
TRAINING_LEASE = 60.0
_STATUS = "id, owner, status, created_at, finished_at, error, request"


def _record(row: dict[str, Any]) -> dict[str, Any]:
    """The status record, as the file store keeps it."""
    return {**{k: row[k] for k in _STATUS.split(", ")}, "request": loads(row["request"])}


class PgModels(PgRows):
    """The model rows of the store at ``url``."""

    what = "the model store"

    def create(self, status: dict[str, Any]) -> None:
        self._run(
            lambda c: c.execute(
                f"INSERT INTO ics_models ({_STATUS}, lease_until) VALUES (%s, %s, %s, %s, %s, "
                "%s, %s, now() + make_interval(secs => %s))",
                (
                    status["id"],
                    status["owner"],
                    status["status"],
                    status["created_at"],
                    status["finished_at"],
                    status["error"],
                    canonical(status["request"]),
                    TRAINING_LEASE,
                ),
            )
        )

    def get(self, model_id: str) -> dict[str, Any] | None:
        row = self._run(
            lambda c: c.execute(
                f"SELECT {_STATUS} FROM ics_models WHERE id = %s", (model_id,)
            ).fetchone()
        )
        return None if row is None else _record(row)

    def all(self, owner: str | None = None) -> list[dict[str, Any]]:
        """The status records (``owner``'s, when given), newest first."""
        rows = self._run(
            lambda c: c.execute(
                f"SELECT {_STATUS} FROM ics_models WHERE %s::text IS NULL OR owner = %s "
                "ORDER BY created_at DESC",
                (owner, owner),
            ).fetchall()
        )
        return [_record(r) for r in rows]

    def delete(self, model_id: str) -> bool:
        cur = self._run(lambda c: c.execute("DELETE FROM ics_models WHERE id = %s", (model_id,)))
        return cur.rowcount == 1

    def renew(self, model_id: str) -> None:
        self._run(
            lambda c: c.execute(
                "UPDATE ics_models SET lease_until = now() + make_interval(secs => %s) "
                "WHERE id = %s AND status = 'training'",
                (TRAINING_LEASE, model_id),
            )
        )

    def finish(
        self,
        model_id: str,
        finished_at: str,
        error: str | None,
        report: str | None = None,
        weights: bytes | None = None,
    ) -> bool:
        """A training's end: ready with its report and weights, or failed with ``error``;
        False if the model was deleted (or ended) meanwhile."""
        cur = self._run(
            lambda c: c.execute(
                "UPDATE ics_models SET status = %s, finished_at = %s, error = %s, report = %s, "
                "weights = %s, lease_until = NULL WHERE id = %s AND status = 'training'",
                ("failed" if error else "ready", finished_at, error, report, weights, model_id),
            )
        )
        return cur.rowcount == 1

    def recover(self, finished_at: str, error: str) -> int:
        """Trainings whose lease has passed (their replica died) are marked failed."""
        cur = self._run(
            lambda c: c.execute(
                "UPDATE ics_models SET status = 'failed', finished_at = %s, error = %s, "
                "lease_until = NULL WHERE status = 'training' AND lease_until < now()",
                (finished_at, error),
            )
        )
        return int(cur.rowcount)

    def report(self, model_id: str) -> dict[str, Any] | None:
        row = self._run(
            lambda c: c.execute(
                "SELECT report FROM ics_models WHERE id = %s", (model_id,)
            ).fetchone()
        )
        value = None if row is None else loads(row["report"])
        return value if isinstance(value, dict) else None

    def weights(self, model_id: str) -> tuple[bytes, str] | None:
        """A ready model's weights (the .npz bytes) and report text."""
        row = self._run(
            lambda c: c.execute(
                "SELECT weights, report FROM ics_models WHERE id = %s AND status = 'ready'",
                (model_id,),
            ).fetchone()
        )
        if row is None or row["weights"] is None or row["report"] is None:
            return None
        return bytes(row["weights"]), str(row["report"])


_SHARED: dict[str, PgModels] = {}


def shared_models(url: str | None) -> PgModels | None:
    """This process's PgModels of ``url`` (None without a URL)."""
    if not url:
        return None
    if url not in _SHARED:
        _SHARED[url] = PgModels(url)
    return _SHARED[url]
