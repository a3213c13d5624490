"""Exports through a real server, each read back by its consumer's own library: the WPL by
pymavlink's waypoint loader, the GeoJSON by shapely, the ROS path's quaternions turned back
into psi, the QGroundControl plan against its documented fields. The legs are then scanned
independently: flown at the exported speeds, every one within the tolerance of the plan and
clear of every zone (shapely), of the region, and of the moving keep-outs (their laws, here)."""

from __future__ import annotations

import copy
import json
import math
import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
import shapely
from pymavlink import mavutil, mavwp
from shapely.geometry import shape

from solvers.model.frame import Frame
from tests.problems import assert_problem, example

NAV_WAYPOINT = mavutil.mavlink.MAV_CMD_NAV_WAYPOINT
CHANGE_SPEED = mavutil.mavlink.MAV_CMD_DO_CHANGE_SPEED
RELATIVE_ALT = mavutil.mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT
#: A chart for case 1 (its positions are metres in this frame).
CASE1_FRAME = {"origin": {"lat": 43.1, "lon": 5.9}}


def _harbour() -> dict[str, Any]:
    body = example("harbour")
    body["method"] = "collocation"
    body["options"] = {"samples": 1001}  # the plan's polyline within 1e-4 m of its curve
    return body


def _case1_on_chart() -> dict[str, Any]:
    body = copy.deepcopy(example("case1"))
    body["method"] = "collocation"
    body["frame"] = CASE1_FRAME
    body["options"]["samples"] = 1001
    return body


@pytest.fixture(scope="module")
def harbour_job(base_url: str) -> dict[str, Any]:
    """The harbour planned as a job: its request and its finished job."""
    req = _harbour()
    resp = httpx.post(base_url + "/jobs", json=req, timeout=30)
    assert resp.status_code == 202, resp.text[:300]
    job_id = resp.json()["id"]
    deadline = time.monotonic() + 240
    while (job := httpx.get(f"{base_url}/jobs/{job_id}", timeout=30).json())["status"] not in (
        "done",
        "failed",
    ):
        assert time.monotonic() < deadline, job["status"]
        time.sleep(0.2)
    assert job["status"] == "done", job["error"]
    assert job["result"]["status"] == "optimal", job["result"]["message"]
    return {"request": req, "job": job}


def _export(base_url: str, job: dict[str, Any], fmt: str, **query: Any) -> httpx.Response:
    resp = httpx.get(f"{base_url}/jobs/{job['id']}/export/{fmt}", params=query, timeout=120)
    assert resp.status_code == 200, resp.text[:500]
    return resp


# -- reading the mission back --------------------------------------------------------------


def _load_wpl(text: str, tmp_path: Path) -> list[Any]:
    path = tmp_path / "mission.waypoints"
    path.write_text(text)
    loader = mavwp.MAVWPLoader()
    count = loader.load(str(path))
    assert count == loader.count() > 2
    return [loader.wp(i) for i in range(loader.count())]


def _flown(frame: Frame, items: list[Any]) -> tuple[np.ndarray, np.ndarray]:
    """The waypoints (2, m) in the plane and the times (m,) the vehicle reaches them at the
    commanded speeds, from the mission items after home."""
    wps = [it for it in items[1:] if it.command == NAV_WAYPOINT]
    speeds = [it.param2 for it in items[1:] if it.command == CHANGE_SPEED]
    lat = np.array([it.x for it in wps])
    lon = np.array([it.y for it in wps])
    x, y = frame.to_local(lat, lon)
    p = np.vstack([x, y])
    legs = np.hypot(*np.diff(p, axis=1))
    assert len(speeds) == legs.size
    t = np.concatenate([[0.0], np.cumsum(legs / np.array(speeds))])
    return p, t


def _scan(
    p: np.ndarray, t: np.ndarray, step: float = 0.002
) -> tuple[np.ndarray, np.ndarray, list[tuple[int, np.ndarray]]]:
    """Dense times and positions along the legs flown at constant speed (and per leg its
    positions)."""
    ts, ps, per_leg = [], [], []
    for k in range(t.size - 1):
        n = max(math.ceil((t[k + 1] - t[k]) / step), 2)
        s = np.linspace(0.0, 1.0, n + 1)
        q = p[:, k : k + 1] + s * (p[:, k + 1 : k + 2] - p[:, k : k + 1])
        ts.append(t[k] + s * (t[k + 1] - t[k]))
        ps.append(q)
        per_leg.append((k, q))
    return np.concatenate(ts), np.hstack(ps), per_leg


def _check_legs(
    req: dict[str, Any],
    plan: dict[str, Any],
    p: np.ndarray,
    t: np.ndarray,
    tolerance: float,
    obstacle_laws: dict[str, tuple[Any, float]],
) -> None:
    """Every leg within tolerance of the plan's path and clear of every zone, the region and
    every moving obstacle (``obstacle_laws``: name -> (centre(t) (2, n), clearance))."""
    origin = req["frame"]["origin"]
    frame = Frame(origin["lat"], origin["lon"])
    tr = plan["trajectory"]
    px, py = frame.to_local(tr["lat"], tr["lon"])
    path = shapely.LineString(np.column_stack([px, py]))
    assert t[-1] == pytest.approx(tr["t"][-1], abs=1e-6)  # arrives at the plan's T
    assert np.hypot(p[0, 0] - px[0], p[1, 0] - py[0]) < 1e-6
    assert np.hypot(p[0, -1] - px[-1], p[1, -1] - py[-1]) < 1e-6
    ts, ps, per_leg = _scan(p, t)
    for _, q in per_leg:
        assert np.max(shapely.distance(shapely.points(q.T), path)) <= tolerance + 1e-3
    legs = [shapely.LineString(p[:, k : k + 2].T) for k in range(t.size - 1)]

    def local(geometry: dict[str, Any]) -> Any:
        g = shape(geometry)
        return shapely.transform(g, lambda c: np.column_stack(frame.to_local(c[:, 1], c[:, 0])))

    for zone in req.get("zones", []):
        polygon = local(zone["geometry"])
        least = min(float(leg.distance(polygon)) for leg in legs)
        assert least >= zone["clearance"] - 1e-9, (zone["name"], least)
    if req.get("region"):
        region = local(req["region"]["geometry"])
        assert all(region.covers(leg) for leg in legs)
        least = min(float(leg.distance(region.boundary)) for leg in legs)
        assert least >= req["region"]["margin"] - 1e-9, least
    for name, (centre, clearance) in obstacle_laws.items():
        d = np.hypot(*(ps - centre(ts)))
        assert float(np.min(d)) >= clearance - 1e-6, (name, float(np.min(d)))


def _vessel(ts: np.ndarray) -> np.ndarray:
    return np.vstack([np.full(ts.size, 12.0), 40 - 2 * ts])


def _ob1(ts: np.ndarray) -> np.ndarray:
    return np.vstack([2.1 * ts, 11 - 2.1 * ts])


# -- the formats ----------------------------------------------------------------------------


def test_the_wpl_is_read_back_by_pymavlink_and_its_legs_are_clear(
    base_url: str, harbour_job: dict[str, Any], tmp_path: Path
) -> None:
    req, job = harbour_job["request"], harbour_job["job"]
    resp = _export(base_url, job, "mavlink-wpl", depth=3.5)
    assert resp.text.startswith("QGC WPL 110\n")
    items = _load_wpl(resp.text, tmp_path)
    home = items[0]
    origin = req["frame"]["origin"]
    frame = Frame(origin["lat"], origin["lon"])
    # home: the start at the surface
    assert (home.command, home.frame, home.z) == (NAV_WAYPOINT, 0, 0.0)
    assert home.x == pytest.approx(req["start"]["lat"], abs=1e-9)
    assert home.y == pytest.approx(req["start"]["lon"], abs=1e-9)
    wps = [it for it in items[1:] if it.command == NAV_WAYPOINT]
    assert all(it.frame == RELATIVE_ALT and it.z == -3.5 for it in wps)
    assert {it.command for it in items[1:]} == {NAV_WAYPOINT, CHANGE_SPEED}
    assert all(it.param1 == 1 and it.param2 > 0 for it in items if it.command == CHANGE_SPEED)
    p, t = _flown(frame, items)
    _check_legs(req, job["result"], p, t, 0.5, {"vessel": (_vessel, 3.0)})


def test_a_tight_tolerance_round_an_active_keep_out(base_url: str, tmp_path: Path) -> None:
    """Case 1 on a chart: the plan runs along its obstacle's keep-out, where every chord cuts
    the circle; the exported legs still keep the clearance (POST /export plans first)."""
    req = _case1_on_chart()
    resp = httpx.post(
        base_url + "/export/mavlink-wpl", json=req, params={"tolerance": 0.02}, timeout=180
    )
    assert resp.status_code == 200, resp.text[:500]
    items = _load_wpl(resp.text, tmp_path)
    frame = Frame(CASE1_FRAME["origin"]["lat"], CASE1_FRAME["origin"]["lon"])
    p, t = _flown(frame, items)
    plan = httpx.post(base_url + "/plan", json=req, timeout=180).json()
    assert plan["status"] == "optimal"
    assert min(c["min_distance"] - c["required"] for c in plan["clearance"]) < 1e-3  # active
    _check_legs(req, plan, p, t, 0.02, {"ob1": (_ob1, 4.0)})
    assert p.shape[1] > 4  # the tolerance asked for more than a few legs


def test_the_qgc_plan_has_qgroundcontrols_fields_and_the_zones_as_its_fence(
    base_url: str, harbour_job: dict[str, Any], tmp_path: Path
) -> None:
    req, job = harbour_job["request"], harbour_job["job"]
    doc = _export(base_url, job, "qgc-plan", depth=2).json()
    assert (doc["fileType"], doc["version"]) == ("Plan", 1)
    assert isinstance(doc["groundStation"], str)
    mission = doc["mission"]
    for key in ("version", "firmwareType", "vehicleType", "cruiseSpeed", "hoverSpeed", "items"):
        assert key in mission, key
    assert mission["version"] == 2 and mission["vehicleType"] == 12  # MAV_TYPE_SUBMARINE
    home = mission["plannedHomePosition"]
    assert home == pytest.approx([req["start"]["lat"], req["start"]["lon"], 0.0], abs=1e-9)
    for k, item in enumerate(mission["items"]):
        assert item["type"] == "SimpleItem" and item["autoContinue"] is True
        assert item["doJumpId"] == k + 1 and len(item["params"]) == 7
        assert isinstance(item["command"], int) and isinstance(item["frame"], int)
    # the same mission as the WPL file, as pymavlink reads it
    wpl = _load_wpl(_export(base_url, job, "mavlink-wpl", depth=2).text, tmp_path)
    assert len(wpl) - 1 == len(mission["items"])
    for it, item in zip(wpl[1:], mission["items"], strict=True):
        assert (it.command, it.frame) == (item["command"], item["frame"])
        assert [it.x, it.y, it.z] == pytest.approx(item["params"][4:], abs=1e-9)
    # the fence: each zone's part an exclusion polygon, the region the inclusion polygon
    fence = doc["geoFence"]
    assert fence["version"] == 2 and fence["circles"] == []
    polygons = [(f["inclusion"], shapely.Polygon([(v[1], v[0]) for v in f["polygon"]]))
                for f in fence["polygons"]]  # fmt: skip
    exclusions = [g for inc, g in polygons if not inc]
    inclusions = [g for inc, g in polygons if inc]
    parts = [
        part for zone in req["zones"] for part in getattr(shape(zone["geometry"]), "geoms", [])
    ] + [shape(z["geometry"]) for z in req["zones"] if z["geometry"]["type"] == "Polygon"]
    assert len(exclusions) == len(parts)
    for part in parts:
        assert any(part.equals(g) for g in exclusions)
    assert len(inclusions) == 1 and inclusions[0].equals(shape(req["region"]["geometry"]))


def test_the_geojson_is_valid_lon_lat_with_times_and_keep_outs(
    base_url: str, harbour_job: dict[str, Any]
) -> None:
    req, job = harbour_job["request"], harbour_job["job"]
    resp = _export(base_url, job, "geojson")
    assert resp.headers["content-type"].startswith("application/geo+json")
    doc = resp.json()
    assert doc["type"] == "FeatureCollection" and "crs" not in doc
    by_kind: dict[str, list[Any]] = {}
    for feature in doc["features"]:
        geometry = shape(feature["geometry"])
        assert geometry.is_valid, feature["properties"]
        by_kind.setdefault(feature["properties"]["kind"], []).append(feature)
    (path,) = by_kind["path"]
    tr = job["result"]["trajectory"]
    coords = np.array(path["geometry"]["coordinates"])
    # [lon, lat]: the first position is the start's longitude, then its latitude
    assert coords[0] == pytest.approx([req["start"]["lon"], req["start"]["lat"]], abs=1e-9)
    assert coords[:, 0] == pytest.approx(tr["lon"], abs=1e-12)
    props = path["properties"]
    assert np.all(np.diff(props["t"]) > 0) and len(props["t"]) == coords.shape[0]
    assert len(props["speed"]) == coords.shape[0] and min(props["speed"]) >= 0
    (start,) = by_kind["start"]
    assert start["geometry"]["coordinates"] == pytest.approx(coords[0].tolist(), abs=1e-9)
    assert {f["properties"]["name"] for f in by_kind["zone"]} == {z["name"] for z in req["zones"]}
    assert shape(by_kind["region"][0]["geometry"]).equals(shape(req["region"]["geometry"]))
    # the vessel's keep-out at a few times: a circle of its clearance about its centre
    origin = req["frame"]["origin"]
    frame = Frame(origin["lat"], origin["lon"])
    keep_outs = by_kind["keep_out"]
    assert len(keep_outs) >= 3
    for feature in keep_outs:
        t = feature["properties"]["t"]
        ring = np.array(feature["geometry"]["coordinates"][0])
        x, y = frame.to_local(ring[:, 1], ring[:, 0])
        centre = _vessel(np.array([t]))[:, 0]
        assert np.hypot(x - centre[0], y - centre[1]) == pytest.approx(3.0, rel=2e-3)
    (wps,) = by_kind["waypoints"]
    assert np.all(np.diff(wps["properties"]["t"]) > 0)


def test_the_ros_path_gives_back_psi(base_url: str, harbour_job: dict[str, Any]) -> None:
    job = harbour_job["job"]
    doc = _export(
        base_url, job, "ros-path", frame_id="odom", start_time=1_700_000_000.25, depth=1
    ).json()
    tr = job["result"]["trajectory"]
    assert doc["header"]["frame_id"] == "odom"
    assert len(doc["poses"]) == len(tr["t"])
    stamps = [p["header"]["stamp"]["sec"] + p["header"]["stamp"]["nanosec"] * 1e-9
              for p in doc["poses"]]  # fmt: skip
    assert stamps[0] == pytest.approx(1_700_000_000.25, abs=1e-6)
    assert np.all(np.diff(stamps) > 0)
    for pose, psi, x, y in zip(doc["poses"], tr["psi"], tr["x"], tr["y"], strict=True):
        q = pose["pose"]["orientation"]
        assert q["x"] ** 2 + q["y"] ** 2 + q["z"] ** 2 + q["w"] ** 2 == pytest.approx(1.0)
        yaw = 2 * math.atan2(q["z"], q["w"])  # ENU yaw, counter-clockwise from east
        back = math.pi / 2 - yaw
        assert math.remainder(back - psi, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)
        position = pose["pose"]["position"]
        assert (position["x"], position["y"], position["z"]) == pytest.approx((y, x, -1.0))


# -- without a frame, and bad input -----------------------------------------------------------


def test_without_a_frame_geojson_is_in_metres_and_autopilots_need_a_frame(base_url: str) -> None:
    req = copy.deepcopy(example("case1"))
    req["method"] = "collocation"
    resp = httpx.post(base_url + "/export/geojson", json=req, timeout=180)
    assert resp.status_code == 200, resp.text[:300]
    doc = json.loads(resp.content)
    path = next(f for f in doc["features"] if f["properties"]["kind"] == "path")
    assert path["geometry"]["coordinates"][0] == pytest.approx([0.0, 0.0], abs=1e-9)
    assert path["geometry"]["coordinates"][-1] == pytest.approx([10.0, 10.0], abs=1e-6)
    for fmt in ("qgc-plan", "mavlink-wpl"):
        body = assert_problem(httpx.post(f"{base_url}/export/{fmt}", json=req, timeout=30), 422)
        assert body["errors"][0]["loc"] == "frame", body
        assert "needs a frame" in body["detail"]


@pytest.mark.parametrize(
    ("query", "where"),
    [
        ({"tolerance": 0}, "tolerance"),
        ({"tolerance": "nan"}, "tolerance"),
        ({"depth": -1}, "depth"),
        ({"frame_id": "a b"}, "frame_id"),
        ({"start_time": "inf"}, "start_time"),
    ],
)
def test_bad_export_options_are_422s_naming_them(
    base_url: str, query: dict[str, Any], where: str
) -> None:
    req = _case1_on_chart()
    resp = httpx.post(base_url + "/export/mavlink-wpl", json=req, params=query, timeout=30)
    body = assert_problem(resp, 422)
    assert any(where in e["loc"] for e in body["errors"]), body


def test_an_unknown_format_or_job(base_url: str, harbour_job: dict[str, Any]) -> None:
    job = harbour_job["job"]
    body = assert_problem(httpx.get(f"{base_url}/jobs/{job['id']}/export/kml", timeout=30), 422)
    assert any("format" in e["loc"] for e in body["errors"]), body
    assert_problem(httpx.get(f"{base_url}/jobs/{'0' * 32}/export/geojson", timeout=30), 404)
