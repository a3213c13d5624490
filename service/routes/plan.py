"""POST /plan: schema -> worker (problem, collocation, verification) -> schema."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Depends, Request
from fastapi.responses import JSONResponse

from schemas.plan import PlanRequest, PlanResponse, TrackingOut
from schemas.track import TrackRequest
from service.config import Settings
from service.limits import app_settings, check_limits
from service.planning import build_problem, run_plan, run_track
from service.workers import WorkerPool

router = APIRouter(tags=["plan"])

_ERRORS: dict[int | str, dict[str, Any]] = {
    422: {"description": "input that cannot be planned (application/problem+json)"},
    413: {"description": "request body too large"},
    503: {"description": "all workers busy; see Retry-After"},
}


def get_pool(request: Request) -> WorkerPool:
    pool: WorkerPool = request.app.state.pool
    return pool


@router.post("/plan", response_model=PlanResponse, responses=_ERRORS)
async def plan(
    req: PlanRequest,
    pool: Annotated[WorkerPool, Depends(get_pool)],
    settings: Annotated[Settings, Depends(app_settings)],
) -> Any:
    """Plan an energy-optimal path, verify it in continuous time, and return it."""
    check_limits(req, settings)
    build_problem(req)  # reject what cannot be planned before taking a worker
    # the worker built the body from PlanResponse and made it JSON-safe: send it as it is
    return JSONResponse(await pool.run(run_plan, req.model_dump(mode="json")))


@router.post("/track", response_model=TrackingOut, responses=_ERRORS, tags=["track"])
async def track(req: TrackRequest, pool: Annotated[WorkerPool, Depends(get_pool)]) -> Any:
    """Track a reference trajectory planned elsewhere with the Slotine-Li controller."""
    return JSONResponse(await pool.run(run_track, req.model_dump(mode="json")))
