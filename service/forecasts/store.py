"""Uploaded forecasts in the data directory: ``<data_dir>/currents/<id>.nc`` (the file as
sent) beside ``<id>.json`` (its owner, when, and the reader's summary). A dataset belongs to
the API key that uploaded it, as a job does: another key's dataset is one that does not
exist. A file is read (and refused) before anything is kept: a refused upload leaves nothing.
Any process with the same data directory (a worker) loads a dataset by its id.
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

from service.forecasts.reader import Forecast, read_forecast

_ID = re.compile(r"^[0-9a-f]{32}$")


class NoSuchDataset(LookupError):
    """No dataset with that id for this owner."""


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
        os.replace(partial, nc)
    finally:
        partial.unlink(missing_ok=True)
    tmp = meta.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(record))
    os.replace(tmp, meta)
    return record


def dataset_record(data_dir: str | Path, dataset_id: str, owner: str) -> dict[str, Any]:
    """The record of the owner's dataset; NoSuchDataset otherwise."""
    if not _ID.match(dataset_id):
        raise NoSuchDataset(dataset_id)
    _, meta = _paths(data_dir, dataset_id)
    try:
        record: dict[str, Any] = json.loads(meta.read_text())
    except (OSError, ValueError):
        raise NoSuchDataset(dataset_id) from None
    if record.get("owner") != owner:
        raise NoSuchDataset(dataset_id)
    return record


def public(record: dict[str, Any]) -> dict[str, Any]:
    """The record as answered (without the owner)."""
    return {k: v for k, v in record.items() if k != "owner"}


def delete_dataset(data_dir: str | Path, dataset_id: str, owner: str) -> None:
    """Remove the owner's dataset; NoSuchDataset otherwise."""
    dataset_record(data_dir, dataset_id, owner)
    nc, meta = _paths(data_dir, dataset_id)
    meta.unlink(missing_ok=True)
    nc.unlink(missing_ok=True)


def load_forecast(data_dir: str | Path, dataset_id: str) -> Forecast:
    """The stored dataset's forecast (read once per file in a process); NoSuchDataset if
    it is not there."""
    if not _ID.match(dataset_id):
        raise NoSuchDataset(dataset_id)
    nc, _ = _paths(data_dir, dataset_id)
    try:
        stamp = nc.stat().st_mtime_ns
    except OSError:
        raise NoSuchDataset(dataset_id) from None
    return _read(str(nc), stamp)


@lru_cache(maxsize=8)
def _read(path: str, stamp: int) -> Forecast:
    return read_forecast(path)


def dataset_records(data_dir: str | Path, owner: str) -> list[dict[str, Any]]:
    """The owner's records, newest first."""
    out = []
    for meta in currents_dir(data_dir).glob("*.json"):
        try:
            record = json.loads(meta.read_text())
        except (OSError, ValueError):
            continue
        if record.get("owner") == owner:
            out.append(record)
    return sorted(out, key=lambda r: str(r.get("created_at")), reverse=True)
