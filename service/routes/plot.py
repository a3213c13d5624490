"""Pictures and page helpers: POST /plot, POST /obstacles, POST /zones, POST /current,
GET /examples, GET /examples/{name}."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from fastapi import APIRouter, HTTPException, Query
from fastapi.responses import JSONResponse, Response
from pydantic import BaseModel, Field, field_validator, model_validator

from schemas.base import StrictModel
from schemas.chart import MAX_ZONES, FrameIn, RegionIn, ZoneIn
from schemas.contacts import ContactIn
from schemas.plan import (
    DEFAULT_UNCERTAINTY_FACTOR,
    MAX_OBSTACLES,
    Current,
    PlanRequest,
    TrackIn,
)
from service.auth import Caller
from service.dependencies import AppSettings, Pool, admit
from service.plot_worker import run_plot
from service.plotting import MEDIA_TYPES, current_samples
from service.problems import obstacle_motion, water_current, widening_of
from service.request_bounds import (
    BoundExceeded,
    check_current_length,
    check_obstacles,
    check_zones,
)
from service.zones import zones_of
from solvers.model.problem import ProblemError
from solvers.motion import compile_law

router = APIRouter(tags=["pictures"])

#: The paper's cases as /plan request bodies.
EXAMPLES_DIR = Path(__file__).resolve().parents[2] / "examples"
_EXAMPLE_NAME = re.compile(r"^[A-Za-z0-9_-]{1,64}$")
#: Most sample times of one POST /obstacles (the most output samples of a plan).
MAX_TIMES = 20001
#: Most grid points along an axis, and samples in all, of one POST /current.
MAX_GRID = 200
MAX_FIELD_SAMPLES = 200_000

_PLOT_RESPONSES: dict[int | str, dict[str, Any]] = {
    200: {
        "content": {"image/png": {}, "image/svg+xml": {}},
        "description": "the plan drawn: paths, keep-out circles at T/4, T/2, 3T/4, T; inputs",
    },
    422: {"description": "input that cannot be planned, or a bad format (problem+json)"},
    413: {"description": "request body too large"},
    503: {"description": "all workers busy; see Retry-After"},
}

#: Strict: a JSON number only (lax mode would take true as 1.0 and "2" as 2.0).
Finite = Annotated[float, Field(strict=True, allow_inf_nan=False)]


class LawObstacle(StrictModel):
    """An obstacle's motion laws or track (as in a /plan request; the clearance is optional
    here)."""

    name: Annotated[str, Field(min_length=1, max_length=64)] | None = None
    x: str | Finite | None = Field(default=None, description="motion law in t, or a number")
    y: str | Finite | None = Field(default=None, description="motion law in t, or a number")
    track: TrackIn | None = Field(default=None, description="the centre as samples")
    clearance: Annotated[float, Field(gt=0, strict=True, allow_inf_nan=False)] | None = None

    @field_validator("x", "y")
    @classmethod
    def _law_compiles(cls, value: str | float | None) -> str | float | None:
        if value is not None:
            compile_law(value)  # a MotionLawError (ValueError) names what and where
        return value

    @model_validator(mode="after")
    def _laws_or_track(self) -> LawObstacle:
        if (self.track is None) != (self.x is not None and self.y is not None) or (
            self.track is not None and (self.x is not None or self.y is not None)
        ):
            raise ValueError("give the motion laws x and y, or a track")
        return self


class ObstaclesRequest(StrictModel):
    """Obstacles and the times at which to place them."""

    obstacles: Annotated[list[LawObstacle], Field(max_length=MAX_OBSTACLES)]
    times: Annotated[list[Finite], Field(min_length=1, max_length=MAX_TIMES)] = Field(
        description="times (s) at which to evaluate every obstacle's centre"
    )
    uncertainty_factor: Annotated[float, Field(ge=0, le=10, allow_inf_nan=False)] = Field(
        default=DEFAULT_UNCERTAINTY_FACTOR,
        description="k of an uncertain track's keep-out clearance + k sigma(t) (as /plan's)",
    )
    frame: FrameIn | None = Field(default=None, description="the chart frame of ``contacts``")
    contacts: Annotated[list[ContactIn], Field(max_length=MAX_OBSTACLES)] = Field(
        default_factory=list,
        description="AIS contacts (as in a /plan request): placed after the obstacles, as "
        "the tracks /plan makes of them",
    )

    @model_validator(mode="after")
    def _contacts_as_tracks(self) -> ObstaclesRequest:
        """The contacts as /plan decodes them (its own validator), appended as tracks."""
        if not self.contacts:
            return self
        plan = PlanRequest.model_validate(
            {
                "frame": None if self.frame is None else self.frame.model_dump(),
                "start": {"x": 0.0, "y": 0.0},
                "goal": {"x": 0.0, "y": 0.0},
                "horizon": 1.0,
                "contacts": [c.model_dump() for c in self.contacts],
            }
        )
        for ob in plan.obstacles:
            track = ob.track
            self.obstacles.append(LawObstacle(name=ob.name, track=track, clearance=ob.clearance))
        self.contacts = []
        return self


class ObstaclePath(BaseModel):
    name: str
    clearance: float | None
    x: list[float]
    y: list[float]
    radius: list[float] | None = Field(
        default=None,
        description="an uncertain track's keep-out radius clearance + k sigma(t) at the times "
        "(m); null when it is the clearance",
    )


class ObstaclesResponse(BaseModel):
    t: list[float]
    obstacles: list[ObstaclePath]


class ZonesRequest(StrictModel):
    """A request's chart parts: its frame, zones and region (as in a /plan request)."""

    frame: FrameIn | None = None
    zones: Annotated[list[ZoneIn], Field(max_length=MAX_ZONES)] = Field(default_factory=list)
    region: RegionIn | None = None


class RingOut(BaseModel):
    x: list[float] = Field(description="x of the ring's positions (m, north with a frame)")
    y: list[float] = Field(description="y (m, east with a frame)")
    hole: bool


class ZoneOut(BaseModel):
    name: str
    kind: Literal["zone", "region"]
    clearance: float = Field(description="a zone's clearance, the region's margin (m)")
    outline_only: bool = Field(
        description="the rings bound where the vehicle may be (the region: draw its edge), "
        "not an area it keeps out of (a zone: fill it)"
    )
    rings: list[RingOut]


class ZonesResponse(BaseModel):
    zones: list[ZoneOut]


class CurrentRequest(StrictModel):
    """A water current and the grid points and times at which to sample it."""

    current: Current
    x: Annotated[list[Finite], Field(min_length=1, max_length=MAX_GRID)] = Field(
        description="the grid's x coordinates (m)"
    )
    y: Annotated[list[Finite], Field(min_length=1, max_length=MAX_GRID)] = Field(
        description="the grid's y coordinates (m)"
    )
    times: Annotated[list[Finite], Field(min_length=1, max_length=MAX_TIMES)] = Field(
        description="times (s); a steady field is answered at the first one only"
    )


class CurrentResponse(BaseModel):
    t: list[float] = Field(description="the times answered (the first only if steady)")
    x: list[float]
    y: list[float]
    vx: list[list[float | None]] = Field(
        description="Vx (m/s) per time, row-major over the grid: index j * len(x) + i for the "
        "point (x[i], y[j]); null where not finite"
    )
    vy: list[list[float | None]] = Field(description="Vy (m/s), as vx")
    steady: bool = Field(description="no dependence on t")
    uniform: bool = Field(description="no dependence on x, y")
    max_speed: float | None = Field(description="largest |V_c| of the samples (m/s)")


@router.post("/plot", responses=_PLOT_RESPONSES, response_class=Response)
async def plot(
    req: PlanRequest,
    pool: Pool,
    settings: AppSettings,
    owner: Caller,
    format: Annotated[
        Literal["png", "svg"], Query(description="image format: png (default) or svg")
    ] = "png",
) -> Response:
    """Plan as POST /plan does and return the plan drawn (planned and drawn in a worker)."""
    admit(req, owner, settings)  # reject what cannot be planned before taking a worker
    image = await pool.run(run_plot, req.model_dump(mode="json"), format)
    return Response(
        content=image,
        media_type=MEDIA_TYPES[format],
        headers={"Content-Disposition": f'inline; filename="plan.{format}"'},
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


@router.post("/current", response_model=CurrentResponse, tags=["page"])
async def current(req: CurrentRequest, settings: AppSettings) -> Any:
    """The water's velocity on a grid at the given times, from the request's ``current`` (the
    planner's own field; for the live page's arrows)."""
    check_current_length(req.current, settings)
    field = water_current(req.current)
    assert field is not None  # a current was given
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
        }
    )


def example_names() -> list[str]:
    """The names of the example request bodies (empty when the folder is not deployed)."""
    if not EXAMPLES_DIR.is_dir():
        return []
    return sorted(p.stem for p in EXAMPLES_DIR.glob("*.json") if _EXAMPLE_NAME.match(p.stem))


def _summary(name: str, body: dict[str, Any]) -> str:
    try:
        s, g = body["start"], body["goal"]
        n = len(body.get("obstacles") or [])
        h = body["horizon"]
        within = f"{h['min']:g} to {h['max']:g}" if isinstance(h, dict) else f"{h:g}"
        return (
            f"({s['x']:g}, {s['y']:g}) to ({g['x']:g}, {g['y']:g}) in {within} s, "
            f"{n} obstacle{'' if n == 1 else 's'}"
        )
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
    """One example as a /plan request body."""
    if name not in example_names():
        raise HTTPException(404, f"no example named {name[:64]!r}; see GET /examples")
    return JSONResponse(json.loads((EXAMPLES_DIR / f"{name}.json").read_text()))
