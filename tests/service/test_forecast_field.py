"""A forecast cut to a plan (:mod:`service.forecasts.field`): east and north on the frame's
axes (x north, y east) with the meridian convergence, at 60 N; depth levels interpolated;
the time window; land cells as a geometry that covers them; and a plan proven clear of the
land of a forecast.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import shapely

from service.forecasts.field import FieldError, plan_field
from service.forecasts.reader import read_forecast
from solvers.direct.planner import PlanOptions, plan_collocation
from solvers.model.frame import Frame
from solvers.model.gridded import gridded_current
from solvers.model.problem import Problem
from solvers.obstacles.zone import Zone
from tests.forecasts import geographic, projected, uniform, write

FRAME = Frame(60.0, 10.0)
#: 4 km by 8 km around the origin (about 0.036 deg of latitude, 0.072 of longitude)
LAT = np.linspace(59.98, 60.02, 41)
LON = np.linspace(9.96, 10.04, 41)


def test_east_and_north_on_the_frames_axes_with_the_convergence(tmp_path: Path) -> None:
    east, north = 0.3, -0.1
    ds = geographic(lambda n, e, h: (0 * n + east, 0 * n + north), LAT, LON)
    write(ds, tmp_path / "f.nc")
    fc = read_forecast(tmp_path / "f.nc")
    corners = np.array([[-1500.0, 1500.0], [-1500.0, 1500.0]])
    field = plan_field(fc, FRAME, None, None, 10.0, corners)
    g = field.grid
    X, Y = np.meshgrid(g.x, g.y, indexing="ij")
    lat, lon = FRAME.to_geo(X.ravel(), Y.ravel())
    gamma = FRAME.convergence(lat, lon).reshape(X.shape)
    assert np.max(np.abs(gamma)) > 5e-4  # 60 N, 2 km off the meridian: 1e-4 m/s of 0.3
    np.testing.assert_allclose(g.vx[:, :, 0], north * np.cos(gamma) + east * np.sin(gamma),
                               atol=1e-12)  # fmt: skip
    np.testing.assert_allclose(g.vy[:, :, 0], east * np.cos(gamma) - north * np.sin(gamma),
                               atol=1e-12)  # fmt: skip
    # on the origin's meridian: uo is the y component, vo the x one
    current = gridded_current(g)
    v = current.velocity(0.0, 0.0, 0.0)[:, 0]
    np.testing.assert_allclose(v, [north, east], atol=1e-9)


def test_depth_between_levels_is_their_interpolation(tmp_path: Path) -> None:
    import xarray as xr

    north, east = np.linspace(-100, 100, 9), np.linspace(-100, 100, 9)
    levels = [projected(uniform(0.0, s), north, east) for s in (0.1, 0.3)]
    ds = xr.concat(levels, dim="depth").assign_coords(depth=("depth", [0.0, 10.0]))
    ds = ds.transpose("time", "depth", "y", "x")
    write(ds, tmp_path / "d.nc")
    fc = read_forecast(tmp_path / "d.nc")
    corners = np.array([[0.0, 10.0], [0.0, 10.0]])
    g = plan_field(fc, None, 2.5, None, 10.0, corners).grid
    np.testing.assert_allclose(g.vy, 0.15)
    with pytest.raises(FieldError, match=r"give current\.depth"):
        plan_field(fc, None, None, None, 10.0, corners)


def test_the_time_window_and_its_span(tmp_path: Path) -> None:
    north = east = np.linspace(-100, 100, 9)
    ds = projected(lambda n, e, h: (0 * n + 0.01 * h, 0 * n), north, east, np.arange(12.0))
    write(ds, tmp_path / "t.nc")
    fc = read_forecast(tmp_path / "t.nc")
    start = np.datetime64("2026-12-23T05:30:00", "ns")
    g = plan_field(fc, None, None, start, 600.0, np.zeros((2, 1))).grid
    assert g.t[0] <= -2 * 3600 and g.t[-1] >= 600 + 2 * 3600 - 1800  # two times beyond
    current = gridded_current(g)
    np.testing.assert_allclose(current.velocity(0, 0, 0)[1], 0.055, atol=1e-12)
    with pytest.raises(FieldError, match="time span"):
        plan_field(fc, None, None, np.datetime64("2026-12-23T11:00", "ns"), 7200.0,
                   np.zeros((2, 1)))  # fmt: skip


def _island(tmp_path: Path) -> tuple[Path, Problem]:
    """A projected forecast with an island of land cells between start and goal."""
    north, east = np.linspace(-40, 80, 25), np.linspace(-40, 40, 17)

    def flow(n: np.ndarray, e: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        u, v = 0 * n - 0.05, 0 * n + 0.02
        land = (np.abs(n - 20) <= 5) & (np.abs(e) <= 5)
        return np.where(land, np.nan, u), np.where(land, np.nan, v)

    write(projected(flow, north, east), tmp_path / "island.nc")
    problem = Problem(start=(0, 0, 0, 0, 0, 0), goal=(40, 0, 0, 0, 0, 0), horizon=30.0)
    return tmp_path / "island.nc", problem


def test_land_cells_become_a_keep_out_the_plan_is_proven_clear_of(tmp_path: Path) -> None:
    path, problem = _island(tmp_path)
    fc = read_forecast(path)
    assert fc.land.sum() == 9  # 3 x 3 cells of 5 m
    corners = np.array([[0.0, 40.0], [0.0, 0.0]])
    field = plan_field(fc, None, None, None, problem.horizon, corners)
    assert field.land is not None
    cells = shapely.box(12.5, -7.5, 27.5, 7.5)  # the cells reach half-way to water nodes
    assert field.land.covers(cells)
    assert field.land.area <= 1.5 * cells.area
    land = Zone("land", field.land, 1.0, ("current", "land_clearance"))
    planned = replace(problem, current=gridded_current(field.grid), obstacles=(land,))
    plan = plan_collocation(planned, PlanOptions(samples=121, max_wall_time=240))
    assert plan.status == "optimal", plan.message
    xy = plan.trajectory.states(np.linspace(0, problem.horizon, 2001))[:2]
    gap = shapely.distance(field.land, shapely.points(xy.T))
    assert gap.min() >= 1.0 - 1e-6, gap.min()
