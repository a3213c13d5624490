"""Exports of a plan (docs/guide/exports.md): POST /export/{format} plans a /plan request and
exports the answer; GET /jobs/{job_id}/export/{format} exports a finished job's. Planned and
written in a worker (the waypoints' checks are the costly part)."""

from __future__ import annotations

import asyncio
from typing import Annotated, Any

from fastapi import APIRouter, Depends, Path, Query
from fastapi.responses import Response

from schemas.fleet import FleetRequest
from service.api.dependencies import AppSettings, PlanBody, Pool, admit
from service.api.jobs import Jobs
from service.auth import Caller
from service.errors import problem_response
from service.inputs.fleet import fleet_job
from service.outputs.exports import (
    FILE_NAMES,
    MEDIA_TYPES,
    ExportFormat,
    ExportOptions,
    NoMission,
    check_format,
    export_answer,
    run_export,
)
from service.outputs.exports.fleet import export_fleet
from service.work.fleet import run_fleet_export
from solvers.model.problem import ProblemError

router = APIRouter(tags=["export"])

_RESPONSES: dict[int | str, dict[str, Any]] = {
    200: {
        "content": {
            "application/geo+json": {},
            "application/json": {},
            "text/plain": {},
        },
        "description": "the file: GeoJSON, a QGroundControl .plan, QGC WPL 110 text or a "
        "nav_msgs/Path as JSON",
    },
    409: {"description": "no plan to export, or (autopilot formats) none proven clear"},
    422: {"description": "input that cannot be planned or exported (application/problem+json)"},
    503: {"description": "all workers busy; see Retry-After"},
}

FormatPath = Annotated[
    ExportFormat, Path(alias="format", description="geojson, qgc-plan, mavlink-wpl or ros-path")
]


def export_options(
    tolerance: Annotated[
        float, Query(gt=0, le=100, description="how far a leg may stray from the plan (m)")
    ] = 0.5,
    depth: Annotated[
        float, Query(ge=0, le=11_000, description="the mission's depth below the surface (m)")
    ] = 0.0,
    frame_id: Annotated[
        str,
        Query(
            min_length=1,
            max_length=64,
            pattern=r"^[A-Za-z_][A-Za-z0-9_/]*$",
            description="ros-path: the header's frame_id",
        ),
    ] = "map",
    start_time: Annotated[
        float, Query(ge=0, le=1e11, description="ros-path: the stamp of t = 0 (s since the epoch)")
    ] = 0.0,
) -> ExportOptions:
    return ExportOptions(tolerance, depth, frame_id, start_time)


Options = Annotated[ExportOptions, Depends(export_options)]
#: A fleet's vehicle whose file is asked for (a fleet's geojson without it: the whole fleet).
Vehicle = Annotated[
    str | None,
    Query(min_length=1, max_length=64, description="a fleet's vehicle (docs/guide/fleet.md)"),
]


def _file(fmt: str, content: bytes) -> Response:
    return Response(
        content,
        media_type=MEDIA_TYPES[fmt],
        headers={"Content-Disposition": f'attachment; filename="{FILE_NAMES[fmt]}"'},
    )


def _no_mission(exc: NoMission) -> Response:
    return problem_response(
        409, str(exc), type_="/problems/no-mission", extra={"title": "Conflict"}
    )


@router.post("/export/{format}", responses=_RESPONSES, response_class=Response)
async def export_plan(
    req: PlanBody,
    fmt: FormatPath,
    options: Options,
    pool: Pool,
    settings: AppSettings,
    owner: Caller,
    vehicle: Vehicle = None,
) -> Response:
    """Plan as POST /plan does, then export the plan as ``format`` (a fleet's: one vehicle's
    file, or the fleet's GeoJSON collection)."""
    if isinstance(req, FleetRequest):
        return await _export_fleet(req, fmt, options, pool, settings, owner, vehicle)
    check_format(req, fmt)
    admit(req, owner, settings)
    try:
        content = await pool.run(run_export, req.model_dump(mode="json"), fmt, options)
    except NoMission as exc:
        return _no_mission(exc)
    return _file(fmt, content)


def _check_fleet_export(req: FleetRequest, fmt: str, vehicle: str | None) -> None:
    """A fleet's export is askable: the format's frame, the vehicle named (one the fleet
    has; none only for the fleet's geojson)."""
    check_format(req.vehicle_request(0), fmt)
    names = [v.name for v in req.vehicles]
    if vehicle is not None and vehicle not in names:
        raise ProblemError(("vehicle",), f"no vehicle is named {vehicle!r}; the fleet has {names}")
    if vehicle is None and fmt != "geojson":
        raise ProblemError(
            ("vehicle",), f"the {fmt} export is one vehicle's: give ?vehicle=<name> of the fleet"
        )


async def _export_fleet(
    req: FleetRequest,
    fmt: str,
    options: ExportOptions,
    pool: Pool,
    settings: AppSettings,
    owner: str,
    vehicle: str | None,
) -> Response:
    _check_fleet_export(req, fmt, vehicle)
    fleet_job(req, settings, owner)  # the fleet's 422s before a worker
    payload = req.model_dump(mode="json")
    try:
        content = await pool.run(run_fleet_export, payload, fmt, options, vehicle)
    except NoMission as exc:
        return _no_mission(exc)
    return _file(fmt, content)


@router.get(
    "/jobs/{job_id}/export/{format}",
    responses={**_RESPONSES, 404: {"description": "no such job"}},
    response_class=Response,
)
async def export_job(
    job_id: str,
    fmt: FormatPath,
    options: Options,
    jobs: Jobs,
    pool: Pool,
    owner: Caller,
    vehicle: Vehicle = None,
) -> Response:
    """A finished job's plan exported as ``format``."""
    job = await asyncio.to_thread(jobs.store.get, job_id, owner)
    if job is None:
        return problem_response(404, f"no job with id {job_id!r}", type_="/problems/no-such-job")
    if job.status != "done" or job.result is None:
        return _no_mission(NoMission(f"job {job_id} is {job.status}: there is no plan yet"))
    try:
        if "vehicles" in job.request:  # a fleet's job
            fleet = FleetRequest.model_validate(job.request)
            _check_fleet_export(fleet, fmt, vehicle)
            args: tuple[Any, ...] = (job.request, job.result, fmt, options, vehicle)
            content = await pool.run(export_fleet, *args)
        else:
            content = await pool.run(export_answer, job.request, job.result, fmt, options)
    except NoMission as exc:
        return _no_mission(exc)
    return _file(fmt, content)
