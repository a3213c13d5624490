"""AIS contacts: sentences built by pyais's own encoder, decoded into track obstacles. The decoded
track against the encoded positions, a constant course predicted as the straight line of the
reported course and speed (pyproj's geodesic, independently), a plan among contacts through a
real server, and every bad sentence's 422 or warning."""

from __future__ import annotations

import copy
import math
from typing import Any

import httpx
import numpy as np
import pytest
from pyais import decode, encode_dict
from pyais.encode import data_to_payload, get_ais_type
from pyais.util import compute_checksum
from pyproj import Geod

from schemas.contacts import DEFAULT_GROWTH, SIGMA_ACCURATE
from schemas.plan import PlanRequest
from service.inputs.problems import build_problem, track_warnings
from solvers.model.frame import Frame
from tests.problems import assert_problem

ORIGIN = {"lat": 59.9075, "lon": 10.73}
FRAME = Frame(ORIGIN["lat"], ORIGIN["lon"])
KNOT = 1852 / 3600
MMSI = 257_123_450
#: AIS resolutions: 1/10000 minute of arc (0.19 m of latitude), 0.1 knot, 0.1 degree.
POSITION_STEP = 0.2


def report(t: float, x: float, y: float, speed: float, course: float, **extra: Any) -> list[Any]:
    """The sentences (one, as pyais encodes a position report) of a report at plane position
    (x, y) (m), speed over ground (m/s) and course (deg), received at t."""
    lat, lon = FRAME.to_geo([x], [y])
    data = {
        "type": 1,
        "mmsi": MMSI,
        "lat": float(lat[0]),
        "lon": float(lon[0]),
        "speed": speed / KNOT,
        "course": course,
        "accuracy": 1,
        **extra,
    }
    return [{"t": t, "sentence": s} for s in encode_dict(data, talker_id="AI", sentence_type="VDM")]


def reported_speed(sentence: str) -> float:
    """The speed over ground (m/s) a sentence reports, as pyais decodes it (0.1 kn steps)."""
    return float(decode(sentence).asdict()["speed"]) * KNOT


def westbound(times: tuple[float, ...] = (-30, -20, -10, 0)) -> list[Any]:
    """A ship on x = 12 m going west (course 270) at 2 m/s, at y = 40 m at t = 0."""
    out = []
    for t in times:
        out += report(t, 12.0, 40.0 - 2.0 * t, 2.0, 270.0)
    return out


def request(contacts: list[Any], **extra: Any) -> dict[str, Any]:
    body: dict[str, Any] = {
        "frame": {"origin": ORIGIN},
        "start": {"x": 0.0, "y": 0.0},
        "goal": {"x": 25.0, "y": 25.0},
        "horizon": 40.0,
        "contacts": contacts,
        "method": "collocation",
    }
    body.update(extra)
    return body


def two_part(data: dict[str, Any], seq_id: int = 3) -> list[str]:
    """A message split into two sentences (as a long message is), by pyais's payload encoder
    and checksum."""
    payload, fill = data_to_payload(get_ais_type(data), data).encode()
    half = len(payload) // 2
    out = []
    for num, (chunk, bits) in enumerate(((payload[:half], 0), (payload[half:], fill)), start=1):
        body = f"!AIVDM,2,{num},{seq_id},A,{chunk},{bits}*00"
        out.append(body[:-2] + f"{compute_checksum(body):02X}")
    return out


# -- decoding, in the schema ----------------------------------------------------------------


def test_the_decoded_track_is_at_the_encoded_positions_and_predicted_on_a_straight_line() -> None:
    req = PlanRequest.model_validate(
        request([{"name": "ship", "ais": westbound(), "clearance": 3}])
    )
    assert req.contacts == []  # became an obstacle: validated again, the same request
    (ob,) = req.obstacles
    assert ob.name == "ship" and ob.track is not None
    assert ob.track.t == [-30, -20, -10, 0]
    xs = np.array(ob.track.x)
    ys = np.array(ob.track.y)
    assert np.max(np.abs(xs - 12.0)) < POSITION_STEP
    assert np.max(np.abs(ys - (40.0 - 2.0 * np.array(ob.track.t)))) < POSITION_STEP
    again = PlanRequest.model_validate(req.model_dump(mode="json"))
    assert [o.name for o in again.obstacles] == ["ship"]
    # beyond the last report: the reported course and speed (0.1 kn resolution), a line
    (obstacle,) = build_problem(req).obstacles
    ts = np.linspace(0.0, 40.0, 41)
    centre = obstacle.sketch(ts).centres
    lat, lon = FRAME.to_geo(centre[0], centre[1])
    speed = reported_speed(westbound()[-1]["sentence"])
    geod = Geod(ellps="WGS84")
    lat0, lon0 = FRAME.to_geo([ob.track.x[-1]], [ob.track.y[-1]])
    elon, elat, _ = geod.fwd(np.full(ts.size, lon0[0]), np.full(ts.size, lat0[0]),
                             np.full(ts.size, 270.0), speed * ts)  # fmt: skip
    ex, ey = FRAME.to_local(elat, elon)
    assert np.max(np.hypot(centre[0] - ex, centre[1] - ey)) < 1e-3
    assert lat[0] == pytest.approx(lat0[0]) and lon[-1] < lon[0]
    warnings = track_warnings(req)
    assert any("over [0, 40] s it is extrapolated" in w for w in warnings)


def test_a_single_report_is_its_course_and_speed() -> None:
    req = PlanRequest.model_validate(
        request([{"ais": report(-5.0, 12.0, 50.0, 1.5, 180.0), "clearance": 2}])
    )
    (ob,) = req.obstacles
    assert ob.name == "contact1" and ob.track is not None and len(ob.track.t) == 2
    (obstacle,) = build_problem(req).obstacles
    centre = obstacle.sketch(np.array([-5.0, 5.0, 30.0])).centres
    speed = reported_speed(report(-5.0, 12.0, 50.0, 1.5, 180.0)[0]["sentence"])
    assert centre[0] == pytest.approx(12.0 - speed * np.array([0.0, 10.0, 35.0]), abs=0.2)
    assert centre[1] == pytest.approx([50.0, 50.0, 50.0], abs=0.2)


def test_a_two_part_message_is_joined_and_class_b_reports_are_read() -> None:
    lat, lon = FRAME.to_geo([12.0], [30.0])
    position = {"mmsi": MMSI, "lat": float(lat[0]), "lon": float(lon[0]), "speed": 2.0,
                "course": 90.0}  # fmt: skip
    parts = two_part({"type": 1, **position})
    ais = [{"t": -20.0, "sentence": parts[0]}, {"t": -19.5, "sentence": parts[1]}]
    b18 = encode_dict({"type": 18, **position}, talker_id="AI", sentence_type="VDM")
    b19 = encode_dict({"type": 19, **position, "shipname": "SKIFF"}, talker_id="AI")
    ais += [{"t": -10.0, "sentence": b18[0]}, {"t": 0.0, "sentence": b19[0]}]
    req = PlanRequest.model_validate(request([{"ais": ais, "clearance": 2}]))
    track = req.obstacles[0].track
    assert track is not None and track.t == [-19.5, -10.0, 0.0]  # the joined one at its end
    assert track.notes == []


# -- through a server -----------------------------------------------------------------------


def test_a_plan_among_contacts_with_a_bad_sentence_skipped(base_url: str) -> None:
    ais = westbound()
    bad = copy.deepcopy(ais[1])
    bad["sentence"] = bad["sentence"][:-2] + ("00" if not bad["sentence"].endswith("00") else "11")
    static = encode_dict({"type": 5, "mmsi": MMSI, "shipname": "WEST"}, talker_id="AI")
    ais = [ais[0], bad, *({"t": -15.0 + 0.1 * i, "sentence": s} for i, s in enumerate(static))]
    ais += westbound((-10, 0))
    resp = httpx.post(
        base_url + "/plan",
        json=request([{"name": "west", "ais": ais, "clearance": 3}]),
        timeout=180,
    )
    assert resp.status_code == 200, resp.text[:500]
    body = resp.json()
    assert body["status"] == "optimal", body["message"]
    (entry,) = body["clearance"]
    assert entry["name"] == "west" and entry["satisfied"] and entry["proven"]
    warnings = " | ".join(body["warnings"])
    assert "obstacle 'west': ais[1]: bad checksum, skipped" in warnings
    assert "ais[2]: message type 5 carries no position, skipped" in warnings
    # the keep-out at the closest approach: clearance + k sigma(t*), sigma from the accuracy
    # flag growing beyond the last report (t = 0) at the default growth
    t_star = entry["at_time"]
    sigma = SIGMA_ACCURATE + DEFAULT_GROWTH * max(t_star, 0.0)
    assert entry["required"] == pytest.approx(3.0 + 2.0 * sigma, rel=1e-9)
    # an independent scan against the ship's reported motion (on x = 12 at 1.955 m/s west)
    tr = body["trajectory"]
    t = np.array(tr["t"])
    d = np.hypot(np.array(tr["x"]) - 12.0, np.array(tr["y"]) - (40.0 - 1.955 * t))
    r = 3.0 + 2.0 * (SIGMA_ACCURATE + DEFAULT_GROWTH * t)
    assert np.min(d - r) >= -POSITION_STEP


def test_uncertainty_factor_zero_plans_against_the_reports_alone(base_url: str) -> None:
    body = request([{"name": "west", "ais": westbound(), "clearance": 3}])
    body["options"] = {"uncertainty_factor": 0}
    answer = httpx.post(base_url + "/plan", json=body, timeout=180).json()
    assert answer["status"] == "optimal", answer["message"]
    assert answer["clearance"][0]["required"] == 3.0
    # drawn, and exported with the keep-out widening in time (k = 2 by default)
    body["options"] = {}
    image = httpx.post(base_url + "/plot", json=body, timeout=180)
    assert image.status_code == 200 and image.content[:4] == b"\x89PNG"
    doc = httpx.post(base_url + "/export/geojson", json=body, timeout=180).json()
    radii = [f["properties"]["radius"] for f in doc["features"]
             if f["properties"]["kind"] == "keep_out"]  # fmt: skip
    assert radii == sorted(radii) and radii[-1] - radii[0] == pytest.approx(2 * 0.1 * 40, rel=1e-9)


def _with(ais: list[Any], **contact: Any) -> dict[str, Any]:
    return request([{"name": "ship", "ais": ais, "clearance": 3, **contact}])


def _not_available() -> list[Any]:
    data = {"type": 1, "mmsi": MMSI, "lat": 91.0, "lon": 181.0, "speed": 3.0, "course": 10.0}
    return [{"t": 0.0, "sentence": s} for s in encode_dict(data, talker_id="AI")]


BAD_REQUESTS = [
    ("not nmea", _with([{"t": 0.0, "sentence": "hello"}]), "contacts[0]", "ais[0].sentence"),
    (
        "times backwards",
        _with(westbound((-10, -20))),
        "contacts[0]",
        "ais[1].t: times must increase",
    ),
    (
        "only a bad checksum",
        _with([{"t": 0.0, "sentence": westbound((0,))[0]["sentence"][:-2] + "FF"}]),
        "contacts[0]",
        "ais[0]: bad checksum",
    ),
    ("not available", _with(_not_available()), "contacts[0]", "position not available"),
    (
        "no speed",
        _with(report(0.0, 12.0, 40.0, 102.3 * KNOT, 90.0)),
        "contacts[0]",
        "without speed and course",
    ),
    (
        "two vessels",
        _with(westbound((-10,)) + report(0.0, 12.0, 40.0, 2.0, 270.0, mmsi=1234567)),
        "contacts[0]",
        "a contact is one vessel",
    ),
    (
        "no frame",
        {**_with(westbound()), "frame": None},
        "contacts",
        "give frame.origin",
    ),
    (
        "a name taken",
        {**_with(westbound()), "obstacles": [{"name": "ship", "x": 5, "y": 5, "clearance": 1}]},
        "body",
        "contacts.0.name",
    ),
]


@pytest.mark.parametrize(
    ("case", "body", "where", "what"), BAD_REQUESTS, ids=[c[0] for c in BAD_REQUESTS]
)
def test_bad_contacts_are_422s_naming_the_contact_and_sentence(
    base_url: str, case: str, body: dict[str, Any], where: str, what: str
) -> None:
    problem = assert_problem(httpx.post(base_url + "/plan", json=body, timeout=60), 422)
    errors = problem["errors"]
    assert any(e["loc"] == where and what in e["msg"] for e in errors), (case, errors)


def test_a_report_skipped_is_warned_not_refused() -> None:
    ais = westbound((-20,)) + _not_available() + westbound((10,))
    ais[1]["t"] = -5.0
    req = PlanRequest.model_validate(_with(ais))
    track = req.obstacles[0].track
    assert track is not None and track.t == [-20, 10]
    assert any("ais[1]: position not available" in n for n in track.notes)
    assert math.isfinite(track.end_velocity[0])  # type: ignore[index]


def test_the_page_places_contacts_as_the_plan_tracks_them(base_url: str) -> None:
    """POST /obstacles (the live page's) with AIS contacts: each comes back after the
    obstacles, at the encoded positions and beyond the last report on its course and speed."""
    body = {
        "obstacles": [{"name": "buoy", "x": 5, "y": 5}],
        "times": [-10.0, 0.0, 5.0],
        "frame": {"origin": ORIGIN},
        "contacts": [{"name": "ferry", "ais": westbound(), "clearance": 5.0}],
    }
    resp = httpx.post(base_url + "/obstacles", json=body, timeout=30)
    assert resp.status_code == 200, resp.text[:300]
    obs = resp.json()["obstacles"]
    assert [o["name"] for o in obs] == ["buoy", "ferry"]
    ferry = obs[1]
    expected = [(12.0, 60.0), (12.0, 40.0), (12.0, 30.0)]  # y = 40 - 2 t (west at 2 m/s)
    for (x, y), ox, oy in zip(expected, ferry["x"], ferry["y"], strict=True):
        assert math.hypot(ox - x, oy - y) < 3 * POSITION_STEP
    problem = assert_problem(
        httpx.post(base_url + "/obstacles", json={**body, "frame": None}, timeout=30), 422
    )
    assert "frame" in str(problem)
