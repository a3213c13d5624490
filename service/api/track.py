"""POST /track: a reference planned elsewhere, tracked by the Slotine-Li controller (in a
worker)."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter
from fastapi.responses import JSONResponse

from schemas.response import TrackingOut
from schemas.tracking import TrackRequest
from service.api.dependencies import Pool
from service.api.plan import ERRORS
from service.work.following import run_track

router = APIRouter(prefix="/track", tags=["track"])


@router.post("", response_model=TrackingOut, responses=ERRORS)
async def track(req: TrackRequest, pool: Pool) -> Any:
    """Track a reference trajectory planned elsewhere with the Slotine-Li controller."""
    return JSONResponse(await pool.run(run_track, req.model_dump(mode="json")))
