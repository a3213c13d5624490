"""Uploaded forecasts in the data directory: ``<data_dir>/currents/<id>.nc`` (the file as
sent) beside ``<id>.json`` (its owner, when, and the reader's summary). A dataset belongs to
the API key that uploaded it, as a job does: another key's dataset is one that does not
exist. A file is read (and refused) before anything is kept: a refused upload leaves nothing.
Any process with the same data directory (a worker) loads a dataset by its id.

With a shared store (``AUVPLAN_DATABASE_URL``) the records and files are kept there
(:mod:`service.forecasts.pg_datasets`), so every replica lists, plans in and deletes every
dataset; a process keeps a copy of a file it plans in (``<id>.nc``, no record beside it) and
reads that while the store still has the dataset.
"""

from __future__ import annotations

import json
import os
import re
import uuid
from datetime import UTC, datetime
from functools import lru_cache
from pathlib import Path
from typing import Any

from service.config import get_settings
from service.forecasts.pg_datasets import PgDatasets, shared_datasets
from service.forecasts.reader import Forecast, read_forecast

_ID = re.compile(r"^[0-9a-f]{32}$")


class NoSuchDataset(LookupError):
    """No dataset with that id for this owner."""


def _shared() -> PgDatasets | None:
    return shared_datasets(get_settings().database_url)


def currents_dir(data_dir: str | Path) -> Path:
    return Path(data_dir) / "currents"


def _paths(data_dir: str | Path, dataset_id: str) -> tuple[Path, Path]:
    root = currents_dir(data_dir)
    return root / f"{dataset_id}.nc", root / f"{dataset_id}.json"


def save_dataset(
    data_dir: str | Path, owner: str, body: bytes, filename: str | None
) -> dict[str, Any]:
    """Read ``body`` as a forecast and keep it; its record (id, created_at, bytes, summary).
    Raises :class:`service.forecasts.reader.ForecastError` (nothing kept) if unusable."""
    root = currents_dir(data_dir)
    root.mkdir(parents=True, exist_ok=True)
    dataset_id = uuid.uuid4().hex
    nc, meta = _paths(data_dir, dataset_id)
    partial = root / f".{dataset_id}.upload"
    try:
        partial.write_bytes(body)
        forecast = read_forecast(partial)
        record = {
            "id": dataset_id,
            "owner": owner,
            "created_at": datetime.now(UTC).isoformat(timespec="seconds").replace("+00:00", "Z"),
            "filename": filename,
            "bytes": len(body),
            "summary": forecast.summary(),
        }
        shared = _shared()
        if shared is not None:  # kept there; this process's copy of the file beside
            shared.put(record, body)
        os.replace(partial, nc)
    finally:
        partial.unlink(missing_ok=True)
    if shared is not None:
        return record
    tmp = meta.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(record))
    os.replace(tmp, meta)
    return record


def dataset_record(data_dir: str | Path, dataset_id: str, owner: str) -> dict[str, Any]:
    """The record of the owner's dataset; NoSuchDataset otherwise."""
    if not _ID.match(dataset_id):
        raise NoSuchDataset(dataset_id)
    shared = _shared()
    record: dict[str, Any] | None
    if shared is not None:
        record = shared.record(dataset_id)
    else:
        try:
            record = json.loads(_paths(data_dir, dataset_id)[1].read_text())
        except (OSError, ValueError):
            record = None
    if record is None or record.get("owner") != owner:
        raise NoSuchDataset(dataset_id)
    return record


def public(record: dict[str, Any]) -> dict[str, Any]:
    """The record as answered (without the owner)."""
    return {k: v for k, v in record.items() if k != "owner"}


def delete_dataset(data_dir: str | Path, dataset_id: str, owner: str) -> None:
    """Remove the owner's dataset; NoSuchDataset otherwise."""
    dataset_record(data_dir, dataset_id, owner)
    shared = _shared()
    if shared is not None and not shared.delete(dataset_id, owner):
        raise NoSuchDataset(dataset_id)  # deleted meanwhile through another replica
    nc, meta = _paths(data_dir, dataset_id)
    meta.unlink(missing_ok=True)
    nc.unlink(missing_ok=True)


def load_forecast(data_dir: str | Path, dataset_id: str) -> Forecast:
    """The stored dataset's forecast (read once per file in a process); NoSuchDataset if
    it is not there."""
    if not _ID.match(dataset_id):
        raise NoSuchDataset(dataset_id)
    nc, _ = _paths(data_dir, dataset_id)
    shared = _shared()
    if shared is not None:
        _fetch(shared, dataset_id, nc)
    try:
        stamp = nc.stat().st_mtime_ns
    except OSError:
        raise NoSuchDataset(dataset_id) from None
    return _read(str(nc), stamp)


def _fetch(shared: PgDatasets, dataset_id: str, nc: Path) -> None:
    """This process's copy of a shared dataset's file at ``nc`` (written once); removed, and
    NoSuchDataset, when the store no longer has the dataset."""
    if shared.record(dataset_id) is None:
        nc.unlink(missing_ok=True)
        raise NoSuchDataset(dataset_id)
    if nc.exists():
        return
    body = shared.body(dataset_id)
    if body is None:
        raise NoSuchDataset(dataset_id)
    nc.parent.mkdir(parents=True, exist_ok=True)
    partial = nc.with_name(f".{dataset_id}.{uuid.uuid4().hex}.fetch")
    partial.write_bytes(body)
    os.replace(partial, nc)


@lru_cache(maxsize=8)
def _read(path: str, stamp: int) -> Forecast:
    return read_forecast(path)


def dataset_records(data_dir: str | Path, owner: str) -> list[dict[str, Any]]:
    """The owner's records, newest first."""
    shared = _shared()
    if shared is not None:
        return shared.records(owner)
    out = []
    for meta in currents_dir(data_dir).glob("*.json"):
        try:
            record = json.loads(meta.read_text())
        except (OSError, ValueError):
            continue
        if record.get("owner") == owner:
            out.append(record)
    return sorted(out, key=lambda r: str(r.get("created_at")), reverse=True)
