"""What a worker process runs for POST /plot: plan, then draw (the event loop never renders)."""

from __future__ import annotations

from typing import Any

from schemas.plan import PlanRequest
from service.inputs.fleet import FleetJob
from service.outputs.fleet_plot import render_fleet
from service.outputs.plotting import FORMATS, Format, render_plan
from service.work.fleet import fleet_body
from service.work.planning import run_plan


def _format(fmt: str) -> Format:
    if fmt not in FORMATS:
        raise ValueError(f"format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    return "svg" if fmt == "svg" else "png"


def run_plot(payload: dict[str, Any], fmt: str) -> bytes:
    """Plan ``payload`` (a /plan request body) and draw it as ``fmt`` ("png" or "svg")."""
    chosen = _format(fmt)
    plan = run_plan(payload)
    request = PlanRequest.model_validate(payload).model_dump(mode="json")
    return render_plan(request, plan, chosen)


def run_fleet_plot(
    job: FleetJob, payload: dict[str, Any], fmt: str, received_at: float | None = None
) -> bytes:
    """Plan a fleet (``job``, admitted from the fleet's /plan body ``payload``) and draw it
    and its answer as ``fmt``."""
    chosen = _format(fmt)
    return render_fleet(payload, fleet_body(job, received_at), chosen)
