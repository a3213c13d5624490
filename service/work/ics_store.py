"""The store of learned costate models (ICS) and the per-process cache of loaded ones.

Files (in ``<data_dir>/ics/``): ``<id>.status.json`` (status, times, the request, the error,
the owner: the id of the API key that created the model, ``""`` for the anonymous service),
and once trained ``<id>.npz`` (weights) and ``<id>.json`` (the report). A model found
``training`` when the service starts was interrupted (the service stopped or died while it
trained): it is marked failed, with that reason.

With a shared store (``AUVPLAN_DATABASE_URL``) the status records, reports and weights are
kept there (``service.work.pg_models``), so every replica sees every model; the files in the
data directory are then the training's output before it is published, and each process's
copy of a ready model's weights.
"""

from __future__ import annotations

import json
import os
import re
import uuid
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from schemas.plan import PlanRequest
from service.config import get_settings
from service.work.pg_models import PgModels, shared_models
from solvers.ics.model import IcsModel, load_model
from solvers.model.problem import ProblemError

_ID = re.compile(r"^[0-9a-f]{32}$")
INTERRUPTED = "the service stopped while the model was training"


def _now() -> str:
    return datetime.now(UTC).isoformat()


def ics_dir(data_dir: str | Path) -> Path:
    return Path(data_dir) / "ics"


def _write_json(path: Path, data: dict[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2))
    os.replace(tmp, path)


class IcsStore:
    """The models of one data directory (status files, weights, reports), or of the shared
    store at ``database_url`` (then the data directory holds local copies)."""

    def __init__(self, data_dir: str | Path, database_url: str | None = None) -> None:
        self.data_dir = str(data_dir)
        self.root = ics_dir(data_dir)
        self.root.mkdir(parents=True, exist_ok=True)
        self.shared: PgModels | None = shared_models(database_url)
        self.recover()

    def _status_path(self, model_id: str) -> Path:
        return self.root / f"{model_id}.status.json"

    def recover(self) -> None:
        """Mark models left ``training`` by a previous process as failed (shared: those
        whose training's lease has passed)."""
        if self.shared is not None:
            self.shared.recover(_now(), INTERRUPTED)
            return
        for path in self.root.glob("*.status.json"):
            try:
                status = json.loads(path.read_text())
            except (OSError, ValueError):
                continue
            if status.get("status") == "training":
                status.update({"status": "failed", "error": INTERRUPTED, "finished_at": _now()})
                _write_json(path, status)

    def create(self, request: dict[str, Any], owner: str = "") -> dict[str, Any]:
        model_id = uuid.uuid4().hex
        status = {
            "id": model_id,
            "owner": owner,
            "status": "training",
            "created_at": _now(),
            "finished_at": None,
            "error": None,
            "request": request,
        }
        if self.shared is not None:
            self.shared.create(status)
        else:
            _write_json(self._status_path(model_id), status)
        return status

    def renew(self, model_id: str) -> None:
        """A training still runs (the shared store's lease; nothing for files)."""
        if self.shared is not None:
            self.shared.renew(model_id)

    def status(self, model_id: str, owner: str | None = None) -> dict[str, Any] | None:
        """The model's status record; None if there is none or (``owner`` given) it is
        another owner's."""
        data = _status_of(self.root, self.shared, model_id)
        if data is None or (owner is not None and model_owner(data) != owner):
            return None
        return data

    def finish(self, model_id: str, error: str | None) -> None:
        if self.shared is not None:
            self._publish(self.shared, model_id, error)
            return
        status = self.status(model_id)
        if status is None:  # deleted while it trained: drop what the worker wrote
            self._remove_files(model_id)
            return
        status.update(
            {
                "status": "failed" if error else "ready",
                "error": error,
                "finished_at": _now(),
            }
        )
        _write_json(self._status_path(model_id), status)

    def _publish(self, shared: PgModels, model_id: str, error: str | None) -> None:
        """A training's end in the shared store: its report and weights with it if ready."""
        stem = self.root / model_id
        report = weights = None
        if error is None:
            try:
                report = stem.with_suffix(".json").read_text()
                weights = stem.with_suffix(".npz").read_bytes()
            except OSError as exc:
                error = f"the trained model's files cannot be read: {exc}"
        if not shared.finish(model_id, _now(), error, report, weights):
            self._remove_files(model_id)  # deleted while it trained

    def describe(self, status: dict[str, Any]) -> dict[str, Any]:
        """The API's view of a model: status, times, error, and the report once ready."""
        request = status.get("request", {})
        report = None
        if status["status"] == "ready" and self.shared is not None:
            report = self.shared.report(status["id"])
        elif status["status"] == "ready":
            try:
                report = json.loads((self.root / f"{status['id']}.json").read_text())
            except (OSError, ValueError):
                report = None
        return {
            "id": status["id"],
            "status": status["status"],
            "created_at": status["created_at"],
            "finished_at": status.get("finished_at"),
            "error": status.get("error"),
            "goal_region": request.get("goal_region", {}),
            "samples": int(request.get("samples", 0)),
            "report": report,
        }

    def all(self, owner: str | None = None) -> list[dict[str, Any]]:
        """The models (``owner``'s, when given), newest first."""
        if self.shared is not None:
            return self.shared.all(owner)
        items = []
        for path in self.root.glob("*.status.json"):
            status = self.status(path.name.split(".")[0], owner)
            if status is not None:
                items.append(status)
        items.sort(key=lambda s: s["created_at"], reverse=True)
        return items

    def delete(self, model_id: str, owner: str | None = None) -> bool:
        if self.status(model_id, owner) is None:
            return False
        if self.shared is not None and not self.shared.delete(model_id):
            return False
        self._status_path(model_id).unlink(missing_ok=True)
        self._remove_files(model_id)
        return True

    def _remove_files(self, model_id: str) -> None:
        for suffix in (".npz", ".json"):
            (self.root / f"{model_id}{suffix}").unlink(missing_ok=True)


_CACHE: dict[str, tuple[float, IcsModel]] = {}


def load_ready(data_dir: str | Path, model_id: str) -> IcsModel:
    """The ready model ``model_id``, from a per-process cache while its file is unchanged.
    ProblemError (at options.ics_model) when there is no such ready model."""
    store_root = ics_dir(data_dir)
    shared = shared_models(get_settings().database_url)
    status = _status_of(store_root, shared, model_id)
    if status is None:
        raise ProblemError(("options", "ics_model"), f"no ICS model with id {model_id!r}")
    if status["status"] != "ready":
        why = f" ({status['error']})" if status.get("error") else ""
        raise ProblemError(
            ("options", "ics_model"),
            f"ICS model {model_id} is {status['status']}{why}, not ready",
        )
    stem = store_root / model_id
    if shared is not None and not stem.with_suffix(".npz").exists():
        _copy_weights(shared, stem)
    try:
        mtime = stem.with_suffix(".npz").stat().st_mtime
    except OSError as exc:
        raise ProblemError(
            ("options", "ics_model"), f"ICS model {model_id} has no weights on disk"
        ) from exc
    cached = _CACHE.get(model_id)
    if cached is not None and cached[0] == mtime:
        return cached[1]
    model = load_model(stem)
    _CACHE[model_id] = (mtime, model)
    return model


def model_owner(status: dict[str, Any]) -> str:
    """The owner of a status record (a model made before owners were kept: anonymous)."""
    return str(status.get("owner") or "")


def check_model_owner(req: PlanRequest, owner: str, data_dir: str | Path) -> None:
    """A plan with method ics may use only the caller's own models: another owner's model is
    refused as one that does not exist (ProblemError at options.ics_model, 422)."""
    model_id = req.options.ics_model
    if req.method != "ics" or not model_id:
        return
    shared = shared_models(get_settings().database_url)
    status = _status_of(ics_dir(data_dir), shared, model_id)
    if status is not None and model_owner(status) != owner:
        raise ProblemError(("options", "ics_model"), f"no ICS model with id {model_id!r}")


def _copy_weights(shared: PgModels, stem: Path) -> None:
    """This process's copy of a ready model's files (written whole, then renamed in)."""
    found = shared.weights(stem.name)
    if found is None:
        return
    weights, report = found
    stem.parent.mkdir(parents=True, exist_ok=True)
    for suffix, data in ((".json", report.encode()), (".npz", weights)):  # the .npz last
        tmp = stem.with_name(f"{stem.name}{suffix}.{os.getpid()}.tmp")
        tmp.write_bytes(data)
        os.replace(tmp, stem.with_suffix(suffix))


def _status_of(root: Path, shared: PgModels | None, model_id: str) -> dict[str, Any] | None:
    """A model's status record, from the shared store when there is one, else its file."""
    if shared is None:
        return _read_status(root, model_id)
    return shared.get(model_id) if _ID.match(model_id) else None


def _read_status(root: Path, model_id: str) -> dict[str, Any] | None:
    if not _ID.match(model_id):
        return None
    try:
        data: dict[str, Any] = json.loads((root / f"{model_id}.status.json").read_text())
    except (OSError, ValueError):
        return None
    return data


def required_model(req: PlanRequest) -> str:
    """The model id of a method ics request: ProblemError at options.ics_model without one."""
    model_id = req.options.ics_model
    if not model_id:
        raise ProblemError(
            ("options", "ics_model"),
            "method 'ics' is not available without a model: set options.ics_model to the id "
            "of a ready model (POST /ics/models trains one)",
        )
    return model_id
