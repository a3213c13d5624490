"""Forecast files for the tests, written by xarray (CF attributes as ocean models write them)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

FloatArray = np.ndarray
#: (north, east, hours) grids -> (u_east, v_north) m/s
Flow = Callable[[FloatArray, FloatArray, FloatArray], tuple[FloatArray, FloatArray]]
START = np.datetime64("2026-12-23T00:00:00", "ns")


def _times(hours: FloatArray) -> FloatArray:
    return START + (np.asarray(hours) * 3600e9).astype("timedelta64[ns]")


def projected(
    flow: Flow, north: FloatArray, east: FloatArray, hours: FloatArray | None = None
) -> xr.Dataset:
    """A forecast on projected x (east) / y (north) axes in metres (the plan's frame)."""
    hours = np.zeros(1) if hours is None else np.asarray(hours, float)
    N, E, H = np.meshgrid(north, east, hours, indexing="ij")
    u, v = flow(N, E, H)
    dims = ("time", "y", "x")
    return xr.Dataset(
        {
            "u": (dims, np.moveaxis(u, -1, 0), {"units": "m s-1"}),
            "v": (dims, np.moveaxis(v, -1, 0), {"units": "m s-1"}),
        },
        coords={
            "time": ("time", _times(hours)),
            "y": ("y", north, {"standard_name": "projection_y_coordinate", "units": "m"}),
            "x": ("x", east, {"standard_name": "projection_x_coordinate", "units": "m"}),
        },
    )


def geographic(
    flow: Flow, lat: FloatArray, lon: FloatArray, hours: FloatArray | None = None
) -> xr.Dataset:
    """A forecast on latitude/longitude (degrees), by standard_name; flow gets (lat, lon)."""
    hours = np.zeros(1) if hours is None else np.asarray(hours, float)
    N, E, H = np.meshgrid(lat, lon, hours, indexing="ij")
    u, v = flow(N, E, H)
    dims = ("time", "lat", "lon")
    return xr.Dataset(
        {
            "east": (dims, np.moveaxis(u, -1, 0), {"standard_name": "eastward_sea_water_velocity"}),
            "north": (
                dims,
                np.moveaxis(v, -1, 0),
                {"standard_name": "northward_sea_water_velocity"},
            ),
        },
        coords={
            "time": ("time", _times(hours)),
            "lat": ("lat", lat, {"standard_name": "latitude", "units": "degrees_north"}),
            "lon": ("lon", lon, {"standard_name": "longitude", "units": "degrees_east"}),
        },
    )


def write(ds: xr.Dataset, path: Path, **encoding: Any) -> bytes:
    """The dataset as NetCDF-4 bytes (also left at ``path``)."""
    ds.to_netcdf(path, engine="netcdf4", encoding=encoding or None)
    return path.read_bytes()


def uniform(vx: float, vy: float) -> Flow:
    """A uniform (Vx north, Vy east) field: u_east = vy, v_north = vx."""
    return lambda n, e, h: (np.full(n.shape, vy), np.full(n.shape, vx))
