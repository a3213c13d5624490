"""POST /plan: schema -> worker (problem, collocation, verification) -> schema.

The plan holds its own budget (options.max_wall_time, counted from the request's arrival); as a
backstop, a worker that has not answered within :func:`backstop_seconds` gets a ``time_limit``
answer without a plan sent for it (the solve is not stopped: see ``WorkerPool.run_within``).
"""

from __future__ import annotations

import time
from typing import Any

from fastapi import APIRouter
from fastapi.responses import Response

from schemas.fleet import FleetRequest, FleetResponse
from schemas.response import PlanResponse
from service.api.dependencies import AppSettings, PlanBody, Pool, admit
from service.auth import Caller
from service.inputs.fleet import fleet_job
from service.outputs.responses import backstop_seconds, no_plan_body, to_json
from service.work.fleet import answer_fleet
from service.work.planning import answer_plan
from service.work.workers import Overdue

router = APIRouter(prefix="/plan", tags=["plan"])

ERRORS: dict[int | str, dict[str, Any]] = {
    422: {"description": "input that cannot be planned (application/problem+json)"},
    413: {"description": "request body too large"},
    503: {"description": "all workers busy; see Retry-After"},
}


@router.post("", response_model=PlanResponse | FleetResponse, responses=ERRORS)
async def plan(req: PlanBody, pool: Pool, settings: AppSettings, owner: Caller) -> Any:
    """Plan an energy-optimal path, verify it in continuous time, and return it; a body with
    ``vehicles`` plans a fleet (docs/guide/fleet.md)."""
    if isinstance(req, FleetRequest):
        return await _plan_fleet(req, pool, settings, owner)
    received, t0 = time.time(), time.monotonic()
    job = admit(req, owner, settings)  # what cannot be planned is rejected before a worker
    limit = backstop_seconds(job.answering.max_wall_time)
    try:
        # the translated request crosses to the worker (pickled: not translated again)
        body = await pool.run_within(
            limit - (time.monotonic() - t0), answer_plan, job, None, received
        )
    except Overdue:
        body = to_json(no_plan_body(job.method_name, job.answering.max_wall_time, limit))
    # the worker built the body with PlanResponse's fields and serialised it: send it as it is
    return Response(body, media_type="application/json")


async def _plan_fleet(req: FleetRequest, pool: Pool, settings: AppSettings, owner: str) -> Any:
    """A fleet: admitted (its 422s before a worker), planned and proven in one worker."""
    received, t0 = time.time(), time.monotonic()
    job = fleet_job(req, settings, owner)
    limit = backstop_seconds(job.max_wall_time)
    try:
        body = await pool.run_within(
            limit - (time.monotonic() - t0), answer_fleet, job, None, received
        )
    except Overdue:
        body = to_json(no_plan_body("collocation", job.max_wall_time, limit))
    return Response(body, media_type="application/json")
