"""POST /plan: schema -> worker (problem, collocation, verification) -> schema.

The plan holds its own budget (options.max_wall_time, counted from the request's arrival); as a
backstop, a worker that has not answered within :func:`backstop_seconds` gets a ``time_limit``
answer without a plan sent for it (the solve is not stopped: see ``WorkerPool.run_within``).
"""

from __future__ import annotations

import time
from typing import Annotated, Any

from fastapi import APIRouter, Depends, Request
from fastapi.responses import JSONResponse, Response

from schemas.plan import PlanRequest, PlanResponse, TrackingOut
from schemas.track import TrackRequest
from service.auth import Caller
from service.config import Settings
from service.ics_store import check_model_owner
from service.limits import app_settings, check_limits
from service.planning import answer_plan, build_problem
from service.responses import no_plan_body, to_json
from service.tracking import run_track
from service.workers import Overdue, WorkerPool

router = APIRouter(tags=["plan"])

_ERRORS: dict[int | str, dict[str, Any]] = {
    422: {"description": "input that cannot be planned (application/problem+json)"},
    413: {"description": "request body too large"},
    503: {"description": "all workers busy; see Retry-After"},
}


#: The backstop: the route answers ``time_limit`` itself after BACKSTOP_FACTOR x max_wall_time
#: + BACKSTOP_EXTRA seconds (the plan's own budget ends it well before, as a rule).
BACKSTOP_FACTOR = 1.5
BACKSTOP_EXTRA = 0.3


def backstop_seconds(max_wall_time: float) -> float:
    return BACKSTOP_FACTOR * max_wall_time + BACKSTOP_EXTRA


def get_pool(request: Request) -> WorkerPool:
    pool: WorkerPool = request.app.state.pool
    return pool


@router.post("/plan", response_model=PlanResponse, responses=_ERRORS)
async def plan(
    req: PlanRequest,
    pool: Annotated[WorkerPool, Depends(get_pool)],
    settings: Annotated[Settings, Depends(app_settings)],
    owner: Caller,
) -> Any:
    """Plan an energy-optimal path, verify it in continuous time, and return it."""
    received, t0 = time.time(), time.monotonic()
    check_limits(req, settings)
    check_model_owner(req, owner, settings.data_dir)
    build_problem(req)  # reject what cannot be planned before taking a worker
    limit = backstop_seconds(req.options.max_wall_time)
    try:
        # the validated request itself crosses to the worker (pickled: not validated again)
        body = await pool.run_within(
            limit - (time.monotonic() - t0), answer_plan, req, None, received
        )
    except Overdue:
        body = to_json(no_plan_body(req, limit))
    # the worker built the body with PlanResponse's fields and serialised it: send it as it is
    return Response(body, media_type="application/json")


@router.post("/track", response_model=TrackingOut, responses=_ERRORS, tags=["track"])
async def track(req: TrackRequest, pool: Annotated[WorkerPool, Depends(get_pool)]) -> Any:
    """Track a reference trajectory planned elsewhere with the Slotine-Li controller."""
    return JSONResponse(await pool.run(run_track, req.model_dump(mode="json")))
