"""What the routes share: the worker pool and the settings as dependencies, and the admission
of a plan request (the one check POST /plan, /plot, /jobs and /batch make before a request
takes a worker or a place in the job queue)."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Request
from pydantic import Discriminator, Tag

from schemas.fleet import FleetRequest
from schemas.plan import UNION_TAG, PlanRequest
from service.config import Settings
from service.forecasts.use import check_dataset_owner
from service.inputs.plan_job import PlanJob, plan_job
from service.inputs.request_bounds import app_settings, check_request_bounds
from service.work.ics_store import check_model_owner
from service.work.workers import WorkerPool


def get_pool(request: Request) -> WorkerPool:
    """The app's worker pool (a route dependency)."""
    pool: WorkerPool = request.app.state.pool
    return pool


Pool = Annotated[WorkerPool, Depends(get_pool)]


def _body_form(value: object) -> str:
    """Which request a /plan body is: a fleet when it has ``vehicles``, else a single plan
    (whose errors are then exactly a single plan's: the tag is left out of locations)."""
    fleet = isinstance(value, dict | FleetRequest) and (
        isinstance(value, FleetRequest) or "vehicles" in value
    )
    return f"{UNION_TAG}fleet" if fleet else f"{UNION_TAG}plan"


#: POST /plan's body: a single plan's request or a fleet's.
PlanBody = Annotated[
    Annotated[PlanRequest, Tag(f"{UNION_TAG}plan")]
    | Annotated[FleetRequest, Tag(f"{UNION_TAG}fleet")],
    Discriminator(_body_form),
]
AppSettings = Annotated[Settings, Depends(app_settings)]


def admit(req: PlanRequest, owner: str, settings: Settings) -> PlanJob:
    """Admit a plan request: within the service's limits, its ICS model (if any) the caller's
    own, and plannable. The answer is the request translated once (its problem built and
    proven, the method's and the tracking's options), what POST /plan sends to a worker; a
    job or a plot stores the request, and its worker translates it again without the proofs
    (see docs/architecture.md). Raises ProblemError (a 422 naming the field)."""
    check_request_bounds(req, settings)
    check_model_owner(req, owner, settings.data_dir)
    check_dataset_owner(req, owner, settings.data_dir)
    return plan_job(req)
