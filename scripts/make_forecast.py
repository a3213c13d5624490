"""Write ``examples/harbour-forecast.nc``: a CF-1.8 ocean forecast around the harbour example's
origin (59.9075 N, 10.73 E), made here (no download).

A tidal stream flows east and west past a round headland, as potential flow round a circle
(Milne-Thomson): with the stream U(t) along east and (e, n) the position from the headland's
centre, r^2 = e^2 + n^2 and radius R,

    u_east  = U (1 - R^2 (e^2 - n^2) / r^4),     v_north = -2 U R^2 e n / r^4,

U(t) = 0.35 cos(2 pi t / 12.42 h) m/s (the M2 tide), weakening with depth as exp(-z / 40 m),
plus a weak 0.03 m/s northward drift. The headland (r < R) and a strip of coast along the
north edge are land (missing values). 121 x 121 cells (about 20 m), 24 hourly times from
2026-12-23T00:00Z, three depth levels; velocities packed as int16 with scale_factor and
_FillValue, as ocean models write them.

    .venv/bin/python scripts/make_forecast.py [--out examples/harbour-forecast.nc]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import xarray as xr

ORIGIN = (59.9075, 10.73)
CELLS = 121
HALF_WIDTH = 1200.0  # m, each side of the origin
HEADLAND = (700.0, 450.0, 220.0)  # centre north, east (m from the origin), radius (m)
COAST_NORTH = 1050.0  # m: land north of this
DEPTHS = (0.0, 10.0, 30.0)
M2_HOURS = 12.42
FILL = -32767
SCALE = 1e-4


def velocities(
    north: np.ndarray, east: np.ndarray, hours: np.ndarray, depth: float
) -> tuple[np.ndarray, np.ndarray]:
    """(u_east, v_north) (time, lat, lon) m/s, NaN on land, at (north, east) m from the origin."""
    n0, e0, radius = HEADLAND
    N, E = np.meshgrid(north - n0, east - e0, indexing="ij")
    r2 = np.maximum(N**2 + E**2, 1.0)
    land = (r2 < radius**2) | (north[:, None] + 0 * east[None, :] > COAST_NORTH)
    stream = 0.35 * np.cos(2 * np.pi * hours / M2_HOURS) * np.exp(-depth / 40.0)
    shape_u = 1 - radius**2 * (E**2 - N**2) / r2**2
    shape_v = -2 * radius**2 * E * N / r2**2
    u = stream[:, None, None] * shape_u[None]
    v = stream[:, None, None] * shape_v[None] + 0.03
    u[:, land] = np.nan
    v[:, land] = np.nan
    return u, v


def forecast() -> xr.Dataset:
    lat0, lon0 = ORIGIN
    metres = np.linspace(-HALF_WIDTH, HALF_WIDTH, CELLS)
    lat = lat0 + metres / 111_412.0  # metres per degree of latitude at 60 N
    lon = lon0 + metres / (111_412.0 * np.cos(np.radians(lat0)) * 0.9983)
    hours = np.arange(24.0)
    u = np.empty((24, len(DEPTHS), CELLS, CELLS))
    v = np.empty_like(u)
    for k, z in enumerate(DEPTHS):
        u[:, k], v[:, k] = velocities(metres, metres, hours, z)
    times = np.datetime64("2026-12-23T00:00:00", "ns") + (hours * 3600e9).astype("timedelta64[ns]")
    dims = ("time", "depth", "latitude", "longitude")
    ds = xr.Dataset(
        {
            "uo": (
                dims,
                u,
                {
                    "standard_name": "eastward_sea_water_velocity",
                    "units": "m s-1",
                    "long_name": "Eastward current",
                },
            ),
            "vo": (
                dims,
                v,
                {
                    "standard_name": "northward_sea_water_velocity",
                    "units": "m s-1",
                    "long_name": "Northward current",
                },
            ),
        },
        coords={
            "time": ("time", times, {"standard_name": "time", "axis": "T"}),
            "depth": (
                "depth",
                np.array(DEPTHS),
                {"standard_name": "depth", "units": "m", "positive": "down", "axis": "Z"},
            ),
            "latitude": (
                "latitude",
                lat,
                {"standard_name": "latitude", "units": "degrees_north", "axis": "Y"},
            ),
            "longitude": (
                "longitude",
                lon,
                {"standard_name": "longitude", "units": "degrees_east", "axis": "X"},
            ),
        },
        attrs={
            "Conventions": "CF-1.8",
            "title": "Tidal stream round a headland (synthetic), Oslo harbour example",
            "source": "scripts/make_forecast.py: potential flow round a circle, M2 tide",
        },
    )
    return ds


def write(path: Path) -> None:
    packed = {"dtype": "int16", "scale_factor": SCALE, "_FillValue": FILL, "zlib": True}
    encoding = {
        "uo": packed,
        "vo": packed,
        "time": {"units": "hours since 2026-12-23 00:00:00", "calendar": "standard"},
    }
    forecast().to_netcdf(path, engine="netcdf4", encoding=encoding)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    default = Path(__file__).resolve().parent.parent / "examples" / "harbour-forecast.nc"
    parser.add_argument("--out", type=Path, default=default)
    args = parser.parse_args()
    write(args.out)
    print(f"wrote {args.out} ({args.out.stat().st_size} bytes)")


if __name__ == "__main__":
    main()
