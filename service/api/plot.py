"""Pictures and page helpers: POST /plot, POST /obstacles, POST /zones, POST /current,
GET /examples, GET /examples/{name}."""

from __future__ import annotations

import json
import re
import time
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from fastapi import APIRouter, HTTPException, Query
from fastapi.responses import JSONResponse, Response

from schemas.fleet import FleetRequest
from schemas.forecast import Current
from schemas.page import (
    CurrentRequest,
    CurrentResponse,
    ObstaclesRequest,
    ObstaclesResponse,
    ZonesRequest,
    ZonesResponse,
)
from service.api.dependencies import AppSettings, PlanBody, Pool, admit
from service.auth import Caller
from service.config import Settings
from service.forecasts.pictures import forecast_of_request, land_rings
from service.forecasts.use import check_dataset_owner
from service.inputs.fleet import fleet_job
from service.inputs.problems import obstacle_motion, water_current, widening_of
from service.inputs.request_bounds import (
    BoundExceeded,
    check_current_length,
    check_obstacles,
    check_zones,
)
from service.inputs.zones import zones_of
from service.outputs.plotting import MEDIA_TYPES, current_samples
from service.work.plot_worker import run_fleet_plot, run_plot
from solvers.model.current import WaterCurrent
from solvers.model.problem import ProblemError

router = APIRouter(tags=["pictures"])

#: The paper's cases as /plan request bodies.
EXAMPLES_DIR = Path(__file__).resolve().parents[2] / "examples"
_EXAMPLE_NAME = re.compile(r"^[A-Za-z0-9_-]{1,64}$")
#: Most samples in all of one POST /current.
MAX_FIELD_SAMPLES = 200_000

_PLOT_RESPONSES: dict[int | str, dict[str, Any]] = {
    200: {
        "content": {"image/png": {}, "image/svg+xml": {}},
        "description": "the plan drawn: paths, keep-out circles at T/4, T/2, 3T/4, T; inputs. "
        "A fleet drawn: every vehicle's path in its own colour among the shared obstacles and "
        "zones, and every pair's distance over time against the separation, the closest "
        "pair marked",
    },
    422: {"description": "input that cannot be planned, or a bad format (problem+json)"},
    413: {"description": "request body too large"},
    503: {"description": "all workers busy; see Retry-After"},
}


@router.post("/plot", responses=_PLOT_RESPONSES, response_class=Response)
async def plot(
    req: PlanBody,
    pool: Pool,
    settings: AppSettings,
    owner: Caller,
    format: Annotated[
        Literal["png", "svg"], Query(description="image format: png (default) or svg")
    ] = "png",
) -> Response:
    """Plan as POST /plan does and return the plan drawn (planned and drawn in a worker); a
    body with ``vehicles`` is a fleet, drawn as one picture (docs/guide/fleet.md)."""
    if isinstance(req, FleetRequest):
        received = time.time()
        job = fleet_job(req, settings, owner)  # its 422s before a worker
        image = await pool.run(run_fleet_plot, job, req.model_dump(mode="json"), format, received)
        name = "fleet"
    else:
        admit(req, owner, settings)  # reject what cannot be planned before taking a worker
        image = await pool.run(run_plot, req.model_dump(mode="json"), format)
        name = "plan"
    return Response(
        content=image,
        media_type=MEDIA_TYPES[format],
        headers={"Content-Disposition": f'inline; filename="{name}.{format}"'},
    )


@router.post("/obstacles", response_model=ObstaclesResponse, tags=["page"])
async def obstacles(req: ObstaclesRequest, settings: AppSettings) -> Any:
    """Each obstacle's centre at the given times, from its motion laws or its track's
    interpolant (for the live page; beyond a track's samples only if it extrapolates)."""
    check_obstacles(req.obstacles, settings)
    if len(req.times) > settings.max_samples:
        raise BoundExceeded(("times",), len(req.times), settings.max_samples, "AUVPLAN_MAX_SAMPLES")
    times = np.asarray(req.times, dtype=float)
    out = []
    for i, ob in enumerate(req.obstacles):
        coords: dict[str, list[float]] = {}
        for axis, motion in zip(("x", "y"), obstacle_motion(ob, i), strict=True):
            values = motion.evaluate(times)
            bad = ~np.isfinite(values)
            if np.any(bad):
                k = int(np.argmax(bad))
                what = "the track is not defined (no extrapolation)" if ob.track else "the law"
                where = ("track",) if ob.track else (axis,)
                raise ProblemError(
                    ("obstacles", i, *where),
                    f"{what} is not finite at t = {times[k]:g} s"
                    if not ob.track
                    else f"{what} at t = {times[k]:g} s",
                )
            coords[axis] = values.tolist()
        widening = widening_of(ob, req.uncertainty_factor)
        radius = None
        if widening is not None and ob.clearance is not None and widening.factor > 0:
            radius = (ob.clearance + widening.at(times)).tolist()
        out.append(
            {"name": ob.name or f"ob{i + 1}", "clearance": ob.clearance, **coords, "radius": radius}
        )
    return JSONResponse({"t": times.tolist(), "obstacles": out})


@router.post("/zones", response_model=ZonesResponse, tags=["page"])
async def zones(req: ZonesRequest, settings: AppSettings) -> Any:
    """The zones and the region in the plane the plans are drawn in (m; with a frame, its
    NED plane), each ring as x and y lists (for the live page: they do not move)."""
    check_zones(req.zones, req.region, req.frame is not None, settings)
    out = []
    for zone in zones_of(req, set()):
        sk = zone.sketch(np.zeros(0))
        rings = [
            {"x": r[0].tolist(), "y": r[1].tolist(), "hole": h}
            for r, h in zip(sk.rings, sk.holes, strict=True)
        ]
        out.append(
            {"name": sk.name, "kind": sk.kind, "clearance": sk.clearance,
             "outline_only": sk.outline_only, "rings": rings}
        )  # fmt: skip
    return JSONResponse({"zones": out})


def page_field(
    req: CurrentRequest, settings: Settings, owner: str
) -> tuple[WaterCurrent, list[dict[str, list[float]]]]:
    """The field of the page's current: a formula compiled, a forecast's or a grid's made
    as the plan of ``req.request`` makes it (ProblemError at ``request`` without one); and
    the forecast's land as rings."""
    if isinstance(req.current, Current):
        check_current_length(req.current, settings)
        field = water_current(req.current)
        assert field is not None  # a current was given
        return field, []
    if req.request is None:
        raise ProblemError(("request",), "a forecast's or a grid's current needs the plan "
                           "request it belongs to")  # fmt: skip
    plan_req = req.request.model_copy(update={"current": req.current})
    check_dataset_owner(plan_req, owner, settings.data_dir)
    field, land = forecast_of_request(plan_req)
    if field is None:
        raise ProblemError(("current",), "the field is still water")
    return field, land_rings(land)


@router.post("/current", response_model=CurrentResponse, tags=["page"])
async def current(req: CurrentRequest, settings: AppSettings, owner: Caller) -> Any:
    """The water's velocity on a grid at the given times, from the request's ``current`` (the
    planner's own field; for the live page's arrows)."""
    field, land = page_field(req, settings, owner)
    times = req.times[:1] if field.steady else req.times
    n = len(req.x) * len(req.y) * len(times)
    if n > MAX_FIELD_SAMPLES:
        raise ProblemError(
            ("times",),
            f"len(x) * len(y) * len(times) = {n} samples; at most {MAX_FIELD_SAMPLES}",
        )
    vx, vy = current_samples(field, req.x, req.y, times)
    speed = np.hypot(vx, vy)
    finite = np.isfinite(speed)

    def rows(v: np.ndarray) -> list[list[float | None]]:
        flat = v.reshape(len(times), -1)
        return [[float(a) if np.isfinite(a) else None for a in row] for row in flat]

    return JSONResponse(
        {
            "t": [float(t) for t in times],
            "x": req.x,
            "y": req.y,
            "vx": rows(vx),
            "vy": rows(vy),
            "steady": field.steady,
            "uniform": field.uniform,
            "max_speed": float(np.max(speed[finite])) if np.any(finite) else None,
            "land": land,
        }
    )


def example_names() -> list[str]:
    """The names of the example request bodies (empty when the folder is not deployed)."""
    if not EXAMPLES_DIR.is_dir():
        return []
    return sorted(p.stem for p in EXAMPLES_DIR.glob("*.json") if _EXAMPLE_NAME.match(p.stem))


def _summary(name: str, body: dict[str, Any]) -> str:
    try:
        n = len(body.get("obstacles") or [])
        obstacles = f"{n} obstacle{'' if n == 1 else 's'}"
        h = body["horizon"]
        within = f"{h['min']:g} to {h['max']:g}" if isinstance(h, dict) else f"{h:g}"
        if "vehicles" in body:  # a fleet
            return (
                f"a fleet of {len(body['vehicles'])} vehicles {body['separation']:g} m apart "
                f"in {within} s, {obstacles}"
            )
        s, g = body["start"], body["goal"]
        return f"({s['x']:g}, {s['y']:g}) to ({g['x']:g}, {g['y']:g}) in {within} s, {obstacles}"
    except (KeyError, TypeError, ValueError):
        return name


@router.get("/examples", tags=["page"])
async def examples() -> dict[str, Any]:
    """The paper's cases, ready to load: names and a one-line summary."""
    listing = []
    for name in example_names():
        body = json.loads((EXAMPLES_DIR / f"{name}.json").read_text())
        listing.append({"name": name, "summary": _summary(name, body)})
    return {"examples": listing}


@router.get("/examples/{name}", tags=["page"], responses={404: {"description": "no such example"}})
async def example(name: str) -> Any:
    """One example as a /plan request body (a single plan's or a fleet's)."""
    if name not in example_names():
        raise HTTPException(404, f"no example named {name[:64]!r}; see GET /examples")
    return JSONResponse(json.loads((EXAMPLES_DIR / f"{name}.json").read_text()))
