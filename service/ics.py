"""Learned costate models in the service: the model store and what the workers run.

Files (in ``<data_dir>/ics/``): ``<id>.status.json`` (status, times, the request, the error,
the owner: the id of the API key that created the model, ``""`` for the anonymous service),
and once trained ``<id>.npz`` (weights) and ``<id>.json`` (the report). A model found
``training`` when the service starts was interrupted (the service stopped or died while it
trained): it is marked failed, with that reason.
"""

from __future__ import annotations

import json
import os
import re
import uuid
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from schemas.ics import SEGMENTS, IcsModelRequest
from schemas.plan import PlanRequest
from service.config import get_settings
from solvers.budget import Budget
from solvers.ics.data import Executor, TrainSettings, train
from solvers.ics.model import IcsModel, load_model
from solvers.ics.scenario import GoalRegion
from solvers.ics.use import ics_plan
from solvers.planner import PlanOptions
from solvers.problem import Problem, ProblemError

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
    """The models of one data directory (status files, weights, reports)."""

    def __init__(self, data_dir: str | Path) -> None:
        self.data_dir = str(data_dir)
        self.root = ics_dir(data_dir)
        self.root.mkdir(parents=True, exist_ok=True)
        self.recover()

    def _status_path(self, model_id: str) -> Path:
        return self.root / f"{model_id}.status.json"

    def recover(self) -> None:
        """Mark models left ``training`` by a previous process as failed."""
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
        _write_json(self._status_path(model_id), status)
        return status

    def status(self, model_id: str, owner: str | None = None) -> dict[str, Any] | None:
        """The model's status record; None if there is none or (``owner`` given) it is
        another owner's."""
        data = _read_status(self.root, model_id)
        if data is None or (owner is not None and model_owner(data) != owner):
            return None
        return data

    def finish(self, model_id: str, error: str | None) -> None:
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

    def describe(self, status: dict[str, Any]) -> dict[str, Any]:
        """The API's view of a model: status, times, error, and the report once ready."""
        request = status.get("request", {})
        report = None
        if status["status"] == "ready":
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
        self._status_path(model_id).unlink(missing_ok=True)
        self._remove_files(model_id)
        return True

    def _remove_files(self, model_id: str) -> None:
        for suffix in (".npz", ".json"):
            (self.root / f"{model_id}{suffix}").unlink(missing_ok=True)


def scenario_problem(req: IcsModelRequest) -> Problem:
    """The scenario as a Problem (its goal the region's centre); ProblemError if unplannable,
    with the location in the /ics/models request."""
    from service.planning import build_problem

    cx, cy = GoalRegion(req.goal_region.x, req.goal_region.y).centre
    plan_req = PlanRequest.model_validate(
        {
            **req.scenario.model_dump(mode="json"),
            "goal": {"x": cx, "y": cy},
            "method": "indirect",
        }
    )
    try:
        return build_problem(plan_req)
    except ProblemError as exc:
        if exc.loc and exc.loc[0] == "goal":
            raise ProblemError(
                ("goal_region",), f"the region's centre is unplannable: {exc.message}"
            ) from exc
        raise ProblemError(("scenario", *exc.loc), exc.message) from exc


def train_job(
    payload: dict[str, Any],
    data_dir: str,
    model_id: str,
    executor: Executor | None = None,
    batch: int = 1,
) -> dict[str, Any]:
    """Train and save a model; returns its report. With ``executor`` (a map) the BVP solves
    of the training data go through it, ``batch`` at a time (the service passes one that
    spreads them over the worker pool); without, they run here one by one."""
    req = IcsModelRequest.model_validate(payload)
    problem = scenario_problem(req)
    region = GoalRegion(req.goal_region.x, req.goal_region.y)
    settings = TrainSettings(
        samples=req.samples,
        mode=req.mode,
        hidden=tuple(req.hidden),
        knots=req.knots,
        segments=SEGMENTS,
        batch=max(1, batch),
    )
    model = train(problem, region, settings, executor, model_id=model_id)
    model.meta["generation"] = {
        "executor": "worker pool" if executor is not None else "in process",
        "batch": settings.batch,
    }
    model.save(ics_dir(data_dir) / model_id)
    return dict(model.meta)


_CACHE: dict[str, tuple[float, IcsModel]] = {}


def load_ready(data_dir: str | Path, model_id: str) -> IcsModel:
    """The ready model ``model_id``, from a per-process cache while its file is unchanged.
    ProblemError (at options.ics_model) when there is no such ready model."""
    store_root = ics_dir(data_dir)
    status = _read_status(store_root, model_id)
    if status is None:
        raise ProblemError(("options", "ics_model"), f"no ICS model with id {model_id!r}")
    if status["status"] != "ready":
        why = f" ({status['error']})" if status.get("error") else ""
        raise ProblemError(
            ("options", "ics_model"),
            f"ICS model {model_id} is {status['status']}{why}, not ready",
        )
    stem = store_root / model_id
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
    status = _read_status(ics_dir(data_dir), model_id)
    if status is not None and model_owner(status) != owner:
        raise ProblemError(("options", "ics_model"), f"no ICS model with id {model_id!r}")


def _read_status(root: Path, model_id: str) -> dict[str, Any] | None:
    if not _ID.match(model_id):
        return None
    try:
        data: dict[str, Any] = json.loads((root / f"{model_id}.status.json").read_text())
    except (OSError, ValueError):
        return None
    return data


def check_ics_request(req: PlanRequest) -> None:
    """Method ics needs a ready model: ProblemError at options.ics_model otherwise."""
    model_id = req.options.ics_model
    if not model_id:
        raise ProblemError(
            ("options", "ics_model"),
            "method 'ics' is not available without a model: set options.ics_model to the id "
            "of a ready model (POST /ics/models trains one)",
        )
    load_ready(get_settings().data_dir, model_id)


def run_ics(
    req: PlanRequest, problem: Problem, options: PlanOptions, budget: Budget | None = None
) -> dict[str, Any]:
    """POST /plan with method ics, in a worker: the ICS answer, or the indirect method's with
    a warning when the model cannot answer (goal outside its domain, another scenario) or
    the polish fails; both within ``budget`` (default: max_wall_time from now)."""
    budget = budget if budget is not None else Budget(options.max_wall_time)
    from service.planning import attach_tracking, json_safe, run_plan, to_response

    assert req.options.ics_model is not None  # checked by build_problem
    model = load_ready(get_settings().data_dir, req.options.ics_model)
    plan, fwd, reason = ics_plan(model, problem, options, req.options.polish, budget)
    if plan is not None and req.options.polish and plan.status != "optimal":
        reason = f"the polished solve is {plan.status} ({plan.message})"
        plan = None
    if plan is None:
        fallback = req.model_copy(update={"method": "indirect"})
        out = run_plan(fallback.model_dump(mode="json"), budget=budget)
        out["warnings"].insert(
            0,
            f"ICS model {req.options.ics_model} not used: {reason}; planned by the indirect "
            "method (collocation warm start) instead",
        )
        info: dict[str, Any] = {"model": req.options.ics_model, "used": False, "reason": reason}
        if fwd is not None and np.isfinite(fwd.terminal_error):
            info["terminal_error"] = fwd.terminal_error
        out["solver"]["ics"] = json_safe(info)
        return dict(out)
    response = to_response(req, plan)
    response.solver["ics"]["used"] = True
    response.solver["ics"]["polish"] = req.options.polish
    attach_tracking(response, req, problem, plan, budget)
    response.solver["budget"] = budget.report()
    response.solver = json_safe(response.solver)
    result: dict[str, Any] = json_safe(response.model_dump(mode="json"))
    return result


__all__ = [
    "INTERRUPTED",
    "IcsStore",
    "check_ics_request",
    "check_model_owner",
    "load_ready",
    "run_ics",
    "train_job",
]
