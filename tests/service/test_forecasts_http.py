"""Ocean forecasts over real HTTP: POST /currents (raw and multipart), its summary, owners
(another API key's dataset is 404), GET/DELETE; plans in a dataset's field (a uniform file
plans the energy of its numbers, a time-varying forecast is proven, a start outside the box
is named); a field given inline; and every bad file a 422 (or 413) naming what is wrong,
nothing stored.
"""

from __future__ import annotations

import copy
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
import xarray as xr

from tests.forecasts import geographic, projected, uniform, write
from tests.problems import EXAMPLES, assert_problem, example
from tests.service.test_access import auth, keyed_server

NETCDF = {"Content-Type": "application/x-netcdf"}
MAX_BYTES = 2_000_000
SAME_ENERGY_RTOL = 1e-6


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[str, Path]]:
    tmp = tmp_path_factory.mktemp("forecasts")
    srv = keyed_server(
        tmp, AUVPLAN_WORKERS="1", AUVPLAN_QUEUE_SIZE="2",
        AUVPLAN_MAX_DATASET_BYTES=str(MAX_BYTES),
    )  # fmt: skip
    try:
        yield srv.start().url, tmp / "data"
    finally:
        srv.stop()


def upload(url: str, body: bytes, kid: str = "alpha") -> httpx.Response:
    return httpx.post(url + "/currents", content=body, headers={**NETCDF, **auth(kid)},
                      timeout=60)  # fmt: skip


def stored(data: Path) -> list[str]:
    root = data / "currents"
    return sorted(p.name for p in root.iterdir()) if root.exists() else []


def plan(url: str, body: dict[str, Any], kid: str = "alpha") -> httpx.Response:
    return httpx.post(url + "/plan", json=body, headers=auth(kid), timeout=300)


def test_upload_summary_owner_and_delete(server: tuple[str, Path]) -> None:
    url, data = server
    body = (EXAMPLES / "harbour-forecast.nc").read_bytes()
    resp = httpx.post(
        url + "/currents", files={"file": ("harbour.nc", body, "application/x-netcdf")},
        headers=auth("alpha"), timeout=60,
    )  # fmt: skip
    assert resp.status_code == 201, resp.text
    got = resp.json()
    assert resp.headers["location"] == f"/currents/{got['id']}"
    s = got["summary"]
    assert s["variables"] == {"eastward": "uo", "northward": "vo"}
    assert s["grid"]["kind"] == "geographic" and s["grid"]["shape"] == [121, 121]
    assert s["time"] == {"start": "2026-12-23T00:00:00Z", "end": "2026-12-23T23:00:00Z",
                         "count": 24}  # fmt: skip
    assert s["depth"] == [0.0, 10.0, 30.0]
    assert s["land_cells"][0] > 0 and 0.5 < s["max_speed"]["value"] < 1.0
    assert got["filename"] == "harbour.nc" and "owner" not in got
    one = f"/currents/{got['id']}"
    assert httpx.get(url + one, headers=auth("alpha")).json()["id"] == got["id"]
    assert_problem(httpx.get(url + one, headers=auth("bravo")), 404)
    assert_problem(httpx.delete(url + one, headers=auth("bravo")), 404)
    ids = [d["id"] for d in httpx.get(url + "/currents", headers=auth("alpha")).json()]
    assert got["id"] in ids
    assert got["id"] not in [d["id"] for d in httpx.get(url + "/currents",
                                                         headers=auth("bravo")).json()]  # fmt: skip
    req = example("harbour")
    req["current"] = {"dataset": got["id"], "depth": 5.0}
    detail = assert_problem(plan(url, req, "bravo"), 422)["detail"]
    assert "no dataset" in detail
    fleet = example("fleet")  # a fleet's shared current too: each vehicle's plan is checked
    fleet["current"] = req["current"]
    for route in ("/plan", "/jobs", "/export/geojson"):
        refused = httpx.post(url + route, json=fleet, headers=auth("bravo"), timeout=60)
        assert "no dataset" in assert_problem(refused, 422)["detail"], route
    assert httpx.delete(url + one, headers=auth("alpha")).status_code == 204
    assert_problem(httpx.get(url + one, headers=auth("alpha")), 404)
    assert not [n for n in stored(data) if got["id"] in n]


def closed_body(current: dict[str, Any]) -> dict[str, Any]:
    return {
        "start": {"x": 0, "y": 0}, "goal": {"x": 40, "y": 10}, "horizon": 25.0,
        "current": current, "method": "collocation", "options": {"max_wall_time": 120},
    }  # fmt: skip


def test_a_uniform_file_plans_the_energy_of_its_numbers(
    server: tuple[str, Path], tmp_path: Path
) -> None:
    url, _ = server
    north, east = np.linspace(-100, 200, 16), np.linspace(-150, 150, 13)
    body = write(projected(uniform(0.15, -0.2), north, east), tmp_path / "u.nc")
    created = upload(url, body)
    assert created.status_code == 201, created.text
    assert created.json()["summary"]["grid"]["kind"] == "projected"
    by_file = plan(url, closed_body({"dataset": created.json()["id"]}))
    by_numbers = plan(url, closed_body({"x": 0.15, "y": -0.2}))
    a, b = (r.json() for r in (by_file, by_numbers))
    assert a["status"] == b["status"] == "optimal", (a["message"], b["message"])
    ea, eb = a["energy"]["objective"], b["energy"]["objective"]
    assert abs(ea - eb) <= SAME_ENERGY_RTOL * eb, (ea, eb)
    assert a["solver"]["current"]["uniform"] is False


def test_an_inline_grid_plans_the_energy_of_its_formula(server: tuple[str, Path]) -> None:
    url, _ = server
    xs, ys = np.linspace(-20, 60, 9), np.linspace(-30, 40, 8)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    grid = {"x": xs.tolist(), "y": ys.tolist(), "vx": (0.1 + 0.004 * Y).tolist(),
            "vy": (-0.05 + 0.002 * X).tolist()}  # fmt: skip
    a = plan(url, closed_body({"grid": grid})).json()
    b = plan(url, closed_body({"x": "0.1 + 0.004*y", "y": "-0.05 + 0.002*x"})).json()
    assert a["status"] == b["status"] == "optimal"
    ea, eb = a["energy"]["objective"], b["energy"]["objective"]
    assert abs(ea - eb) <= SAME_ENERGY_RTOL * eb, (ea, eb)
    bad = copy.deepcopy(grid)
    bad["x"][3] = bad["x"][2]
    body = assert_problem(plan(url, closed_body({"grid": bad})), 422)
    assert "strictly increasing" in body["detail"]


def test_the_example_forecast_plans_the_harbour(server: tuple[str, Path]) -> None:
    url, _ = server
    created = upload(url, (EXAMPLES / "harbour-forecast.nc").read_bytes())
    assert created.status_code == 201, created.text
    req = example("harbour")
    req["method"] = "collocation"
    req["options"] = {"max_wall_time": 240}
    req["current"] = {"dataset": created.json()["id"], "depth": 5.0,
                      "start_time": "2026-12-23T06:00:00Z"}  # fmt: skip
    got = plan(url, req).json()
    assert got["status"] == "optimal", got["message"]
    assert "re-simulated" in got["message"]
    late = copy.deepcopy(req)
    late["current"]["start_time"] = "2026-12-23T23:59:50Z"
    assert "time span" in assert_problem(plan(url, late), 422)["detail"]
    deep = copy.deepcopy(req)
    deep["current"]["depth"] = 50.0
    assert "outside the forecast's levels" in assert_problem(plan(url, deep), 422)["detail"]
    far = copy.deepcopy(req)
    far["goal"] = {"lat": 59.95, "lon": 10.73}
    body = assert_problem(plan(url, far), 422)
    assert body["detail"].startswith("goal") and "outside the forecast's box" in body["detail"]


def _bad_files(tmp: Path) -> dict[str, tuple[bytes, str]]:
    """name -> (file, what the 422 must say)."""
    lat, lon = np.linspace(59.9, 59.91, 6), np.linspace(10.7, 10.72, 7)
    good = geographic(uniform(0.1, 0.1), lat, lon, np.arange(3.0))
    out: dict[str, tuple[bytes, str]] = {"not-netcdf": (b"CDF? no, a text file\n" * 10,
                                                        "not a readable NetCDF")}  # fmt: skip
    out["no-velocity"] = (
        write(good.rename({"east": "temp", "north": "salt"}).drop_attrs(deep=True),
              tmp / "nv.nc"),
        "no water velocity variables",
    )  # fmt: skip
    shuffled = good.assign_coords(lon=("lon", lon[[0, 2, 1, 3, 4, 5, 6]], good.lon.attrs))
    out["non-monotonic"] = (write(shuffled, tmp / "nm.nc"), "not strictly monotonic")
    land = good.copy(deep=True)
    land["east"][:] = np.nan
    land["north"][:] = np.nan
    out["all-land"] = (write(land, tmp / "al.nc"), "every cell is land")
    holes = good.copy(deep=True)
    holes["east"][1, 2, 3] = np.nan
    out["nan-in-water"] = (write(holes, tmp / "nan.nc"), "a water cell has no value")
    raw = good.assign_coords(time=("time", np.arange(3.0)))
    out["time-without-units"] = (write(raw, tmp / "tu.nc"), "it has no units")
    LAT, LON = np.meshgrid(lat, lon, indexing="ij")
    curvi = xr.Dataset(
        {"uo": (("j", "i"), np.zeros(LAT.shape)), "vo": (("j", "i"), np.zeros(LAT.shape))},
        coords={"lat": (("j", "i"), LAT, {"standard_name": "latitude"}),
                "lon": (("j", "i"), LON, {"standard_name": "longitude"})},
    )  # fmt: skip
    out["curvilinear"] = (write(curvi, tmp / "cv.nc"), "curvilinear grid is not supported")
    return out


def test_bad_files_are_named_and_nothing_is_stored(
    server: tuple[str, Path], tmp_path: Path
) -> None:
    url, data = server
    before = stored(data)
    for name, (body, says) in _bad_files(tmp_path).items():
        detail = assert_problem(upload(url, body, "charlie"), 422)["detail"]
        assert says in detail, (name, detail)
    big = assert_problem(upload(url, b"\0" * (MAX_BYTES + 1), "charlie"), 413)
    assert str(MAX_BYTES) in big["detail"]
    assert stored(data) == before
    assert httpx.get(url + "/currents", headers=auth("charlie")).json() == []


def test_the_pictures_draw_the_forecast_and_its_land(
    server: tuple[str, Path], tmp_path: Path
) -> None:
    url, _ = server
    north, east = np.linspace(-40, 80, 25), np.linspace(-40, 40, 17)

    def flow(n: np.ndarray, e: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        land = (np.abs(n - 20) <= 5) & (np.abs(e - 25) <= 5)
        return np.where(land, np.nan, 0 * n + 0.05), np.where(land, np.nan, 0 * n - 0.1)

    created = upload(url, write(projected(flow, north, east), tmp_path / "i.nc"))
    assert created.status_code == 201, created.text
    req = closed_body({"dataset": created.json()["id"], "land_clearance": 2.0})
    pic = httpx.post(url + "/plot?format=svg", json=req, headers=auth("alpha"), timeout=300)
    assert pic.status_code == 200, pic.text[:300]
    assert "land (forecast)" in pic.text
    page = httpx.post(
        url + "/current", headers=auth("alpha"), timeout=60,
        json={"current": req["current"], "x": [0.0, 10.0], "y": [0.0], "times": [0.0],
              "request": req},
    )  # fmt: skip
    assert page.status_code == 200, page.text
    np.testing.assert_allclose(page.json()["vx"][0], [-0.1, -0.1], atol=1e-9)
    np.testing.assert_allclose(page.json()["vy"][0], [0.05, 0.05], atol=1e-9)
    (ring,) = page.json()["land"]
    assert min(ring["x"]) <= 12.5 and max(ring["y"]) >= 32.5  # covers the cells
    alone = httpx.post(url + "/current", headers=auth("alpha"), json={
        "current": req["current"], "x": [0.0], "y": [0.0], "times": [0.0]})  # fmt: skip
    assert "needs the plan request" in assert_problem(alone, 422)["detail"]


def test_a_job_plans_in_a_dataset(server: tuple[str, Path], tmp_path: Path) -> None:
    url, _ = server
    north, east = np.linspace(-100, 200, 16), np.linspace(-150, 150, 13)
    created = upload(url, write(projected(uniform(0.1, 0.05), north, east), tmp_path / "j.nc"))
    job = httpx.post(url + "/jobs", json=closed_body({"dataset": created.json()["id"]}),
                     headers=auth("alpha"), timeout=60)  # fmt: skip
    assert job.status_code == 202, job.text
    deadline = time.monotonic() + 300
    while True:
        got = httpx.get(url + f"/jobs/{job.json()['id']}", headers=auth("alpha")).json()
        if got["status"] not in ("queued", "running"):
            break
        assert time.monotonic() < deadline
        time.sleep(0.5)
    assert got["status"] == "done", got
    assert got["result"]["status"] == "optimal", got["result"]["message"]
    other = httpx.post(url + "/jobs", json=closed_body({"dataset": created.json()["id"]}),
                       headers=auth("bravo"), timeout=60)  # fmt: skip
    assert "no dataset" in assert_problem(other, 422)["detail"]


def test_a_replanning_session_plans_in_a_forecast(server: tuple[str, Path], tmp_path: Path) -> None:
    """WS /replan in a forecast that changes in time: each step plans in the field shifted to
    its window (the step's plan starts at the measured state at its mission time, ends at the
    goal at T, re-simulated in that field); another key's dataset is refused at the start."""
    import json

    from websockets.sync.client import connect

    url, _ = server
    north, east = np.linspace(-100, 200, 16), np.linspace(-150, 150, 13)

    def tide(n: np.ndarray, e: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return 0.05 + 0.1 * h, 0.1 - 0.05 * h  # east, north (m/s), turning over the hour

    hours = np.array([0.0, 0.005, 0.01])  # 0, 18 and 36 s: the field varies over the plan
    created = upload(url, write(projected(tide, north, east, hours), tmp_path / "tide.nc"))
    assert created.status_code == 201, created.text
    request = closed_body({"dataset": created.json()["id"]})
    request["options"] = {"max_wall_time": 60, "samples": 101}
    ws_url = url.replace("http://", "ws://") + "/replan"
    with connect(ws_url, additional_headers=auth("bravo"), proxy=None) as ws:
        ws.send(json.dumps({"type": "start", "request": request, "deadline": 10.0}))
        refused = json.loads(ws.recv(timeout=60))
        assert refused["type"] == "error" and "no dataset" in refused["detail"], refused
    with connect(ws_url, additional_headers=auth("alpha"), proxy=None, max_size=2**24) as ws:
        ws.send(json.dumps({"type": "start", "request": request, "deadline": 10.0}))
        first = json.loads(ws.recv(timeout=120))
        assert first["type"] == "plan" and first["status"] == "optimal", first
        traj = first["trajectory"]
        t = 8.0
        state = {n: float(np.interp(t, traj["t"], traj[n])) for n in traj if n != "t"}
        state["y"] += 0.05  # off the plan
        ws.send(json.dumps({"type": "update", "t": t, "state": state}))
        step = json.loads(ws.recv(timeout=120))
        assert step["type"] == "plan" and step["status"] == "optimal", step.get("message")
        got = step["trajectory"]
        assert got["t"][0] == t and got["t"][-1] == 25.0
        assert got["x"][0] == state["x"] and got["y"][0] == state["y"]
        assert abs(got["x"][-1] - 40) < 1e-6 and abs(got["y"][-1] - 10) < 1e-6
