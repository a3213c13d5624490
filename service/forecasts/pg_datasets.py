"""Uploaded forecasts in the shared PostgreSQL store (``datasets``): a dataset uploaded
through one replica is listed, planned in and deleted through every one.

A row holds the dataset's record (JSON text: id, owner, when, size, the reader's summary) and
the file as sent. Each process that plans in a dataset writes the file once into its own data
directory and reads it from there (a dataset never changes). One connection per process,
opened on first use and again after it breaks; a store that cannot be reached raises
StoreUnavailable (the routes answer 503).
"""

from __future__ import annotations

from typing import Any

from service.work.jobs.records import canonical, loads
from service.work.pg_rows import PgRows


class PgDatasets(PgRows):
    """The dataset rows of the store at ``url``."""

    what = "the dataset store"

    def put(self, record: dict[str, Any], body: bytes) -> None:
        """Keep a dataset (its record and file bytes)."""
        self._run(
            lambda c: c.execute(
                "INSERT INTO datasets (id, owner, created_at, record, body) "
                "VALUES (%s, %s, %s, %s, %s)",
                (record["id"], record["owner"], record["created_at"], canonical(record), body),
            )
        )

    def record(self, dataset_id: str) -> dict[str, Any] | None:
        row = self._run(
            lambda c: c.execute(
                "SELECT record FROM datasets WHERE id = %s", (dataset_id,)
            ).fetchone()
        )
        value = None if row is None else loads(row["record"])
        return value if isinstance(value, dict) else None

    def body(self, dataset_id: str) -> bytes | None:
        """The file as uploaded, or None."""
        row = self._run(
            lambda c: c.execute("SELECT body FROM datasets WHERE id = %s", (dataset_id,)).fetchone()
        )
        return None if row is None else bytes(row["body"])

    def records(self, owner: str) -> list[dict[str, Any]]:
        """The owner's records, newest first."""
        rows = self._run(
            lambda c: c.execute(
                "SELECT record FROM datasets WHERE owner = %s ORDER BY created_at DESC, id",
                (owner,),
            ).fetchall()
        )
        return [loads(r["record"]) for r in rows]

    def delete(self, dataset_id: str, owner: str) -> bool:
        cur = self._run(
            lambda c: c.execute(
                "DELETE FROM datasets WHERE id = %s AND owner = %s", (dataset_id, owner)
            )
        )
        return cur.rowcount == 1


_SHARED: dict[str, PgDatasets] = {}


def shared_datasets(url: str | None) -> PgDatasets | None:
    """This process's PgDatasets of ``url`` (None without a URL: the data directory's files)."""
    if not url:
        return None
    if url not in _SHARED:
        _SHARED[url] = PgDatasets(url)
    return _SHARED[url]
