"""Ocean forecasts: POST /currents (a CF-NetCDF file, as a raw ``application/x-netcdf`` body or
a multipart form's file), GET /currents, GET /currents/{id}, DELETE /currents/{id}.

A file is read before it is kept (:mod:`service.forecasts.store`): a file that cannot be a
forecast is a 422 naming what is wrong, one over ``AUVPLAN_MAX_DATASET_BYTES`` a 413, and
neither leaves anything behind. A dataset belongs to the API key that uploaded it; another
key's is 404, as one that does not exist. A plan uses one as ``current: {"dataset": id}``.
"""

from __future__ import annotations

import asyncio
from typing import Any

from fastapi import APIRouter, Request
from fastapi.responses import JSONResponse, Response

from schemas.forecast import DatasetOut
from service.auth import Caller
from service.errors import problem_response
from service.forecasts.reader import ForecastError
from service.forecasts.store import (
    NoSuchDataset,
    dataset_record,
    dataset_records,
    delete_dataset,
    public,
    save_dataset,
)
from service.inputs.request_bounds import app_settings

router = APIRouter(prefix="/currents", tags=["currents"])

NETCDF_TYPES = ("application/x-netcdf", "application/netcdf", "application/octet-stream")
_PROBLEMS: dict[int | str, dict[str, Any]] = {
    404: {"description": "no such dataset (application/problem+json)"},
}


def _not_found(dataset_id: str) -> JSONResponse:
    return problem_response(
        404, f"no dataset with id {dataset_id!r}", type_="/problems/no-such-dataset"
    )


async def _file_of(request: Request) -> tuple[bytes, str | None] | JSONResponse:
    """The uploaded file's bytes and name, or the problem response saying why not."""
    media = request.headers.get("content-type", "").split(";")[0].strip().lower()
    if media in NETCDF_TYPES:
        return await request.body(), None
    if media == "multipart/form-data":
        form = await request.form()
        files = [v for v in form.values() if hasattr(v, "read")]
        if len(files) != 1:
            return problem_response(
                422, f"the form must hold exactly one file, got {len(files)}",
                type_="/problems/bad-forecast",
            )  # fmt: skip
        upload: Any = files[0]
        return await upload.read(), upload.filename
    return problem_response(
        415, f"expected a body of type application/x-netcdf or multipart/form-data, got "
        f"{media or 'none'!r}", type_="/problems/unsupported-media-type",
    )  # fmt: skip


_UPLOAD_BODY = {
    "requestBody": {
        "required": True,
        "description": "the NetCDF file: its bytes as the body (Content-Type "
        "application/x-netcdf, application/netcdf or application/octet-stream), or a "
        "multipart/form-data field 'file'",
        "content": {
            "application/octet-stream": {"schema": {"type": "string", "format": "binary"}},
            "multipart/form-data": {
                "schema": {
                    "type": "object",
                    "properties": {"file": {"type": "string", "format": "binary"}},
                    "required": ["file"],
                }
            },
        },
    }
}


@router.post(
    "",
    status_code=201,
    response_model=DatasetOut,
    openapi_extra=_UPLOAD_BODY,
    responses={
        413: {"description": "file larger than AUVPLAN_MAX_DATASET_BYTES"},
        415: {"description": "neither application/x-netcdf nor multipart/form-data"},
        422: {"description": "not a usable forecast: what is wrong, and nothing kept"},
    },
)
async def upload_forecast(request: Request, owner: Caller) -> Any:
    """Keep a CF-NetCDF forecast (eastward/northward sea water velocity on latitude/longitude
    or projected x/y axes) and answer its id and what was found in it."""
    settings = app_settings(request)
    got = await _file_of(request)
    if isinstance(got, JSONResponse):
        return got
    body, filename = got
    if len(body) > settings.max_dataset_bytes:
        return problem_response(
            413, f"file of {len(body)} bytes; at most {settings.max_dataset_bytes} "
            "(AUVPLAN_MAX_DATASET_BYTES)", type_="/problems/too-large",
        )  # fmt: skip
    if not body:
        return problem_response(422, "the file is empty", type_="/problems/bad-forecast")
    try:
        record = await asyncio.to_thread(save_dataset, settings.data_dir, owner, body, filename)
    except ForecastError as exc:
        return problem_response(422, f"not a usable forecast: {exc}",
                                type_="/problems/bad-forecast")  # fmt: skip
    return JSONResponse(
        public(record), status_code=201, headers={"Location": f"/currents/{record['id']}"}
    )


@router.get("", response_model=list[DatasetOut])
async def list_forecasts(request: Request, owner: Caller) -> Any:
    """The caller's datasets, newest first."""
    records = await asyncio.to_thread(dataset_records, app_settings(request).data_dir, owner)
    return [public(r) for r in records]


@router.get("/{dataset_id}", response_model=DatasetOut, responses=_PROBLEMS)
async def get_forecast(dataset_id: str, request: Request, owner: Caller) -> Any:
    """A dataset's record; another API key's is 404."""
    try:
        return public(dataset_record(app_settings(request).data_dir, dataset_id, owner))
    except NoSuchDataset:
        return _not_found(dataset_id)


@router.delete("/{dataset_id}", status_code=204, response_class=Response, responses=_PROBLEMS)
async def delete_forecast(dataset_id: str, request: Request, owner: Caller) -> Response:
    """Remove a dataset (plans already admitted with it are not affected)."""
    try:
        await asyncio.to_thread(delete_dataset, app_settings(request).data_dir, dataset_id, owner)
    except NoSuchDataset:
        return _not_found(dataset_id)
    return Response(status_code=204)
