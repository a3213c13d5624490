"""What a worker process runs for POST /plot: plan, then draw (the event loop never renders)."""

from __future__ import annotations

from typing import Any

from schemas.plan import PlanRequest
from service.outputs.plotting import FORMATS, Format, render_plan
from service.work.planning import run_plan


def run_plot(payload: dict[str, Any], fmt: str) -> bytes:
    """Plan ``payload`` (a /plan request body) and draw it as ``fmt`` ("png" or "svg")."""
    if fmt not in FORMATS:
        raise ValueError(f"format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    plan = run_plan(payload)
    request = PlanRequest.model_validate(payload).model_dump(mode="json")
    chosen: Format = "svg" if fmt == "svg" else "png"
    return render_plan(request, plan, chosen)
