"""Read an ocean forecast (CF-NetCDF) into a :class:`Forecast`: the eastward and northward
water velocity on 1-D axes, at its times and depth levels, land masked.

xarray decodes the file (CF time units, ``_FillValue`` and ``missing_value`` to NaN,
``scale_factor`` / ``add_offset``) on the netCDF4 engine; nothing here reads the format. A
reader answers one question, as OpenDrift's do: the velocity at a position, depth and time
(:mod:`service.forecasts.field` asks it on the plan's grid).

* Velocities: by CF ``standard_name`` (``eastward_sea_water_velocity``,
  ``northward_sea_water_velocity``, and their ``surface_`` and ``baroclinic_`` forms), else by
  the common names ``uo``/``vo``, ``u``/``v``, ``water_u``/``water_v``, ``east_vel``/``north_vel``.
* Horizontal axes: latitude and longitude in degrees (1-D; a curvilinear grid of 2-D
  coordinates is refused), or projected ``x`` (east) and ``y`` (north) in metres in the plan's
  local frame (``projection_x_coordinate`` / ``projection_y_coordinate``). Either may decrease
  (it is turned round); it must be strictly monotonic.
* Time: optional (one field for all times); if present it must decode to instants (units
  ``<unit> since <date>``). Depth: optional, positive down (m), strictly monotonic.
* Land: a cell missing at every time of a level is land there; a cell missing at some times
  only, or in one component only, is an error (NaN in water).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

EAST_NAMES = (
    "eastward_sea_water_velocity",
    "surface_eastward_sea_water_velocity",
    "baroclinic_eastward_sea_water_velocity",
)
NORTH_NAMES = tuple(n.replace("eastward", "northward") for n in EAST_NAMES)
#: Variable names tried when no standard_name matches: (east, north).
COMMON_NAMES = (("uo", "vo"), ("u", "v"), ("water_u", "water_v"), ("east_vel", "north_vel"))
LAT_NAMES = ("latitude", "lat", "nav_lat", "y_lat")
LON_NAMES = ("longitude", "lon", "nav_lon", "x_lon")
DEPTH_NAMES = ("depth", "deptht", "depthu", "z", "lev", "level", "s_rho")


class ForecastError(ValueError):
    """A file that cannot be used as a forecast; the message says what and where."""


@dataclass(frozen=True, eq=False)
class Forecast:
    """A forecast's water velocity, axes increasing.

    Attributes
    ----------
    geographic : True: ``north`` is latitude, ``east`` longitude (degrees); False (projected):
        ``north`` is x, ``east`` y of the local frame (m).
    north : (nn,)  east : (ne,)  depth : (nz,) m, or None (no depth axis).
    times : (nt,) datetime64[ns], or None (a steady field).
    u_east, v_north : (nt, nz, nn, ne) m/s, NaN on land (nt, nz = 1 without the axis).
    land : (nz, nn, ne) True where a level's cell is land.
    names : (east variable, north variable).
    """

    geographic: bool
    north: FloatArray
    east: FloatArray
    depth: FloatArray | None
    times: NDArray[np.datetime64] | None
    u_east: FloatArray
    v_north: FloatArray
    land: BoolArray
    names: tuple[str, str]

    def summary(self) -> dict[str, Any]:
        """What the file holds, for POST /currents' answer (JSON-ready)."""
        speed = np.hypot(self.u_east, self.v_north)
        k = np.nanargmax(np.where(np.isnan(speed), -1.0, speed))
        it, iz, jn, je = np.unravel_index(k, speed.shape)
        unit = "degrees" if self.geographic else "m"
        label = ("latitude", "longitude") if self.geographic else ("x", "y")
        return {
            "variables": {"eastward": self.names[0], "northward": self.names[1]},
            "grid": {
                "kind": "geographic" if self.geographic else "projected",
                "shape": [int(self.north.size), int(self.east.size)],
                "axes": list(label),
                "spacing": [_spacing(self.north), _spacing(self.east)],
                "units": unit,
            },
            "time": None
            if self.times is None
            else {
                "start": _iso(self.times[0]),
                "end": _iso(self.times[-1]),
                "count": int(self.times.size),
            },
            "depth": None if self.depth is None else [float(d) for d in self.depth],
            "bbox": {
                f"{label[0]}_min": float(self.north[0]),
                f"{label[0]}_max": float(self.north[-1]),
                f"{label[1]}_min": float(self.east[0]),
                f"{label[1]}_max": float(self.east[-1]),
            },
            "land_cells": [int(n) for n in self.land.sum(axis=(1, 2))],
            "water_cells": [int(n) for n in (~self.land).sum(axis=(1, 2))],
            "max_speed": {
                "value": float(speed[it, iz, jn, je]),
                label[0]: float(self.north[jn]),
                label[1]: float(self.east[je]),
                "depth": None if self.depth is None else float(self.depth[iz]),
                "time": None if self.times is None else _iso(self.times[it]),
            },
        }


def _spacing(axis: FloatArray) -> float | None:
    return float(np.median(np.diff(axis))) if axis.size > 1 else None


def _iso(t: np.datetime64) -> str:
    return str(np.datetime_as_string(t.astype("datetime64[s]"), unit="s")) + "Z"


def read_forecast(path: str | Path) -> Forecast:
    """The forecast in a NetCDF file; ForecastError naming what is wrong."""
    try:
        ds = xr.open_dataset(path, engine="netcdf4", decode_times=True, mask_and_scale=True)
    except (OSError, ValueError, TypeError, KeyError, IndexError) as exc:
        raise ForecastError(f"not a readable NetCDF file ({_short(exc)})") from None
    try:
        with ds:
            return _forecast(ds)
    except (ValueError, TypeError, KeyError, IndexError, OverflowError) as exc:
        if isinstance(exc, ForecastError):
            raise
        raise ForecastError(f"the file could not be decoded ({_short(exc)})") from None


def _short(exc: Exception) -> str:
    text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    return text[:200]


def find_velocity(ds: xr.Dataset) -> tuple[str, str]:
    """The (east, north) variable names: by standard_name, else by common names."""
    by_standard: dict[str, str] = {}
    for name, var in ds.data_vars.items():
        standard = str(var.attrs.get("standard_name", ""))
        by_standard.setdefault(standard, str(name))
    for east, north in zip(EAST_NAMES, NORTH_NAMES, strict=True):
        if east in by_standard and north in by_standard:
            return by_standard[east], by_standard[north]
    for east, north in COMMON_NAMES:
        if east in ds.data_vars and north in ds.data_vars:
            return east, north
    have = ", ".join(sorted(str(n) for n in ds.data_vars)) or "none"
    raise ForecastError(
        "no water velocity variables: expected standard_name eastward_sea_water_velocity and "
        "northward_sea_water_velocity, or variables named uo/vo, u/v or water_u/water_v; "
        f"the file's variables: {have}"
    )


def _role(ds: xr.Dataset, dim: str) -> str:
    """What a dimension is: time, depth, lat, lon, x, y, or other."""
    coord = ds[dim] if dim in ds.variables else None
    attrs = coord.attrs if coord is not None else {}
    standard = str(attrs.get("standard_name", "")).lower()
    axis = str(attrs.get("axis", "")).upper()
    units = str(attrs.get("units", "")).lower()
    name = dim.lower()
    if standard == "time" or axis == "T" or name in ("time", "t", "ocean_time"):
        return "time"
    if standard == "latitude" or (units.startswith("degree") and units.endswith(("n", "north"))):
        return "lat"
    if standard == "longitude" or (units.startswith("degree") and units.endswith(("e", "east"))):
        return "lon"
    if name in LAT_NAMES:
        return "lat"
    if name in LON_NAMES:
        return "lon"
    if standard == "depth" or axis == "Z" or name in DEPTH_NAMES:
        return "depth"
    if standard == "projection_x_coordinate" or name == "x":
        return "x"
    if standard == "projection_y_coordinate" or name == "y":
        return "y"
    return "other"


def _forecast(ds: xr.Dataset) -> Forecast:
    east_name, north_name = find_velocity(ds)
    u, v = ds[east_name], ds[north_name]
    if u.dims != v.dims:
        raise ForecastError(
            f"{east_name} has dimensions {u.dims} but {north_name} has {v.dims}; "
            "they must be on the same grid"
        )
    _refuse_curvilinear(ds)
    roles = {str(d): _role(ds, str(d)) for d in u.dims}
    geographic, n_role, e_role = _horizontal(roles, east_name)
    order = [d for want in ("time", "depth", n_role, e_role) for d, r in roles.items() if r == want]
    for d, _r in roles.items():
        if d not in order and u.sizes[d] != 1:
            raise ForecastError(
                f"{east_name}: dimension {d!r} ({u.sizes[d]} values) is not time, depth, "
                "latitude/longitude or x/y"
            )
    u = u.squeeze([d for d in roles if d not in order]).transpose(*order)
    v = v.squeeze([d for d in roles if d not in order]).transpose(*order)
    dims = {r: d for d, r in roles.items() if d in order}
    times = _time_axis(ds, dims.get("time"))
    depth = _axis(ds, dims["depth"], "depth") if "depth" in dims else None
    north = _axis(ds, dims[n_role], dims[n_role])
    east = _axis(ds, dims[e_role], dims[e_role])
    ua = np.asarray(u.values, dtype=float)
    va = np.asarray(v.values, dtype=float)
    if times is None:
        ua, va = ua[None], va[None]
    if depth is None:
        ua, va = ua[:, None], va[:, None]
    ua, va, north, east, depth = _increasing(ua, va, north, east, depth)
    land = _land(ua, va, north, east, depth, times, geographic)
    return Forecast(geographic, north, east, depth, times, ua, va, land, (east_name, north_name))


def _refuse_curvilinear(ds: xr.Dataset) -> None:
    for name, var in ds.variables.items():
        if _role(ds, str(name)) in ("lat", "lon") and var.ndim > 1:
            raise ForecastError(
                f"coordinate {name!r} is {var.ndim}-D: a curvilinear grid is not supported; "
                "give the field on 1-D latitude and longitude axes (or projected x/y)"
            )


def _horizontal(roles: dict[str, str], var: str) -> tuple[bool, str, str]:
    found = set(roles.values())
    if {"lat", "lon"} <= found:
        return True, "lat", "lon"
    if {"x", "y"} <= found:
        return False, "y", "x"  # projected y is north (the frame's x), x is east
    raise ForecastError(
        f"{var}: no horizontal axes; expected 1-D latitude and longitude (degrees) or "
        f"projected x and y (m), got dimensions {list(roles)}"
    )


def _axis(ds: xr.Dataset, dim: str, what: str) -> FloatArray:
    if dim not in ds.variables:
        raise ForecastError(f"axis {dim!r} has no coordinate values")
    a = np.asarray(ds[dim].values, dtype=float)
    if a.ndim != 1 or not np.all(np.isfinite(a)):
        raise ForecastError(f"axis {what!r} must be 1-D and finite")
    if a.size > 1:
        d = np.diff(a)
        if not (np.all(d > 0) or np.all(d < 0)):
            k = int(np.argmax(np.sign(d) != np.sign(d[0]))) if np.any(d) else 0
            raise ForecastError(
                f"axis {what!r} is not strictly monotonic (at index {k + 1}: "
                f"{a[k]:.9g} then {a[k + 1]:.9g})"
            )
    return a


def _time_axis(ds: xr.Dataset, dim: str | None) -> NDArray[np.datetime64] | None:
    if dim is None:
        return None
    if dim not in ds.variables:
        raise ForecastError(f"time axis {dim!r} has no coordinate values")
    raw = ds[dim]
    if not np.issubdtype(raw.dtype, np.datetime64):
        units = raw.attrs.get("units") or raw.encoding.get("units")
        raise ForecastError(
            f"time axis {dim!r} does not decode to instants: "
            + (
                "it has no units"
                if not units
                else f"units {units!r} are not '<unit> since <date>' in the standard calendar"
            )
            + " (CF: e.g. units = 'hours since 2026-12-23 00:00:00')"
        )
    t = np.asarray(raw.values).astype("datetime64[ns]")
    if np.any(np.isnat(t)):
        raise ForecastError(f"time axis {dim!r} has a missing value")
    if t.size > 1 and not np.all(np.diff(t) > np.timedelta64(0, "ns")):
        k = int(np.argmax(~(np.diff(t) > np.timedelta64(0, "ns"))))
        raise ForecastError(
            f"time axis {dim!r} is not strictly increasing (index {k + 1}: {_iso(t[k])} then "
            f"{_iso(t[k + 1])})"
        )
    return t


def _increasing(
    ua: FloatArray, va: FloatArray, north: FloatArray, east: FloatArray, depth: FloatArray | None
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray | None]:
    """Every axis increasing: reversed ones turned round, with the values."""
    for axis, arr in ((2, north), (3, east)):
        if arr.size > 1 and arr[1] < arr[0]:
            ua, va = np.flip(ua, axis), np.flip(va, axis)
    north = np.sort(north)
    east = np.sort(east)
    if depth is not None and depth.size > 1 and depth[1] < depth[0]:
        ua, va, depth = np.flip(ua, 1), np.flip(va, 1), depth[::-1].copy()
    return np.ascontiguousarray(ua), np.ascontiguousarray(va), north, east, depth


def _land(
    ua: FloatArray,
    va: FloatArray,
    north: FloatArray,
    east: FloatArray,
    depth: FloatArray | None,
    times: NDArray[np.datetime64] | None,
    geographic: bool,
) -> BoolArray:
    """(nz, nn, ne) land cells; ForecastError for NaN in water or no water at all."""
    missing = np.isnan(ua) | np.isnan(va)
    land: BoolArray = np.asarray(missing.all(axis=0), dtype=bool)
    partial = missing & ~land[None]
    if np.any(partial):
        it, iz, jn, je = np.argwhere(partial)[0]
        n, e = ("latitude", "longitude") if geographic else ("x", "y")
        when = "" if times is None else f", time {_iso(times[it])}"
        level = "" if depth is None else f", depth {depth[iz]:g} m"
        raise ForecastError(
            f"a water cell has no value (NaN) at {n} {north[jn]:.6g}, {e} {east[je]:.6g}"
            f"{level}{when}: a cell must be missing at every time (land) or at none"
        )
    if np.all(land):
        raise ForecastError("every cell is land (missing): the file has no water")
    speed = np.hypot(np.where(missing, 0.0, ua), np.where(missing, 0.0, va))
    if np.any(speed > 20.0):
        it, iz, jn, je = np.argwhere(speed > 20.0)[0]
        raise ForecastError(
            f"speed {speed[it, iz, jn, je]:.6g} m/s at index (time {it}, depth {iz}, "
            f"{jn}, {je}) is not a sea current (at most 20 m/s)"
        )
    return np.asarray(land, dtype=bool)
