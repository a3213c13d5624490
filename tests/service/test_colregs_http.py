"""The rules of the road through a real server: head-on, crossing from starboard and from port,
overtaking, and the same from AIS sentences (pyais's encoder).

The plane is NED (x north, y east): the vehicle goes north along x, and +y, east, is its
starboard side. Every side is checked here, independently of the service: the vessel's motion
evaluated by numpy from the test's own numbers, and the side read off the returned samples
(which side of the vessel the vehicle is on when it comes abeam; where it crosses the
vessel's course line).
"""

from __future__ import annotations

import copy
from typing import Any

import httpx
import numpy as np
import pytest
import shapely
import shapely.geometry
from shapely.geometry import box

from tests.service.test_contacts_http import ORIGIN, report

T = 12.0
GOAL = 24.0  # the vehicle goes north from (0, 0) to (24, 0) in T


def request(obstacle: dict[str, Any], colregs: Any = True, **options: Any) -> dict[str, Any]:
    return {
        "start": {"x": 0, "y": 0},
        "goal": {"x": GOAL, "y": 0},
        "horizon": T,
        "obstacles": [obstacle],
        "limits": {"X": 700},
        "method": "collocation",
        "options": {"samples": 2001, "max_wall_time": 60, "colregs": colregs, **options},
    }


def plan(base_url: str, body: dict[str, Any]) -> dict[str, Any]:
    resp = httpx.post(base_url + "/plan", json=body, timeout=180)
    assert resp.status_code == 200, resp.text[:500]
    answer: dict[str, Any] = resp.json()
    assert answer["status"] == "optimal", answer["message"]
    return answer


def samples(answer: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    tr = answer["trajectory"]
    return np.asarray(tr["t"]), np.vstack([tr["x"], tr["y"]])


def first_crossing(values: np.ndarray) -> int:
    """The first sample after which ``values`` changes sign."""
    change = np.nonzero((values[:-1] > 0) != (values[1:] > 0))[0]
    assert change.size, "never crosses"
    return int(change[0])


#: a south-bound ship a metre to the vehicle's starboard (y = 1)
HEAD_ON = {"name": "ship", "x": "26 - 1.0*t", "y": "1", "clearance": 3.0, "vessel": True}


def head_on_side(answer: dict[str, Any], y: float = 1.0) -> str:
    """The side of a south-bound ship on ``y`` the vehicle is on where it comes abeam (x
    equal): the ship's starboard side is west of it (y smaller)."""
    t, p = samples(answer)
    k = first_crossing(p[0] - (26.0 - t))
    return "starboard" if p[1, k] < y else "port"


def test_head_on_passes_port_to_port_proven(base_url: str) -> None:
    free = plan(base_url, request(HEAD_ON, colregs=False))
    assert "colregs" not in free or free["colregs"] is None
    assert head_on_side(free) == "starboard"  # the cheapest side: the ship is to starboard
    ruled = plan(base_url, request(HEAD_ON))
    assert head_on_side(ruled) == "port"
    (entry,) = ruled["colregs"]
    assert entry["encounter"] == "head_on" and entry["rule"] == "rule 14"
    assert entry["side_required"] == entry["side_taken"] == "port" and entry["proven"]
    keep = {c["name"]: c for c in ruled["clearance"]}
    assert keep["ship"]["satisfied"] and keep[entry["keep_out"]]["satisfied"]
    ring = entry["keep_out_polygon"]  # off the ship's starboard side: y in [0, 3 a]
    assert min(ring["y"]) == 0.0 and max(ring["y"]) == pytest.approx(9.0)
    assert ruled["energy"]["objective"] > free["energy"]["objective"]


#: a west-bound ship from the vehicle's starboard side (east, +y)
CROSSING_STARBOARD = {"name": "ship", "x": "12", "y": "15 - 2*t", "clearance": 3.0,
                      "vessel": True}  # fmt: skip


def crossing_side(answer: dict[str, Any], y0: float, vy: float) -> str:
    """A ship on x = 12 at y0 + vy t: where the vehicle crosses its course line, ahead of it
    is the way it goes."""
    t, p = samples(answer)
    k = first_crossing(p[0] - 12.0)
    ship_y = y0 + vy * t[k]
    return "ahead" if (p[1, k] - ship_y) * vy > 0 else "astern"


def test_crossing_from_starboard_gives_way_astern(base_url: str) -> None:
    free = plan(base_url, request(CROSSING_STARBOARD, colregs=False))
    assert crossing_side(free, 15.0, -2.0) == "ahead"  # what rule 15 forbids
    ruled = plan(base_url, request(CROSSING_STARBOARD))
    assert crossing_side(ruled, 15.0, -2.0) == "astern"
    (entry,) = ruled["colregs"]
    assert entry["encounter"] == "crossing_give_way" and entry["rule"] == "rule 15"
    assert entry["side_required"] == entry["side_taken"] == "astern" and entry["proven"]


def test_crossing_from_port_stands_on_and_says_so(base_url: str) -> None:
    """Standing on (rule 17): no keep-out, the answer says the vessel is to give way, and the
    plan keeps nearer its straight course while the vessel is near than the rule-free plan
    (a cost on leaving it, at the expense of some energy); without that cost, the rule-free
    plan itself."""
    ship = {"name": "ship", "x": "12", "y": "-15 + 2*t", "clearance": 3.0, "vessel": True}
    free = plan(base_url, request(ship, colregs=False))
    ruled = plan(base_url, request(ship, colregs={"stand_on_weight": 1e5}))
    (entry,) = ruled["colregs"]
    assert entry["encounter"] == "crossing_stand_on" and entry["rule"] == "rule 17"
    assert entry["keep_out"] is None and entry["side_required"] is None
    assert "expected to give way" in entry["note"] and entry["proven"]
    assert [c["name"] for c in ruled["clearance"]] == ["ship"]  # no keep-out added

    def deviation(answer: dict[str, Any]) -> float:
        t, p = samples(answer)  # from the straight course (2 m/s north) while the ship is near
        near = np.hypot(2 * t - 12, -15 + 2 * t) <= 9.0  # the risk distance: 3 clearances
        return float(np.max(np.hypot(p[0] - 2 * t, p[1])[near]))

    assert deviation(ruled) < deviation(free) - 0.02
    assert ruled["energy"]["objective"] > free["energy"]["objective"]
    unweighted = plan(base_url, request(ship, colregs={"stand_on_weight": 0}))
    assert unweighted["energy"]["objective"] == pytest.approx(free["energy"]["objective"], rel=1e-6)
    both = plan(base_url, {**request(ship), "method": "both"})  # not the energy alone: no BVP
    assert both["solver"]["indirect"]["status"] == "not_run"
    assert "stand-on course" in both["solver"]["indirect"]["message"]


def test_overtaking_keeps_out_of_the_wider_keep_out(base_url: str) -> None:
    ship = {"name": "slow", "x": "6 + 0.8*t", "y": "0.5", "clearance": 2.0, "vessel": True}
    ruled = plan(base_url, request(ship))
    (entry,) = ruled["colregs"]
    assert entry["encounter"] == "overtaking" and entry["proven"]
    # the default keep-out: 1.6 clearances each way about the ship, kept 0.25 m from
    t, p = samples(ruled)
    gap = [box(6 + 0.8 * ti - 3.2, 0.5 - 3.2, 6 + 0.8 * ti + 3.2, 0.5 + 3.2).distance(
        shapely.Point(*q)) for ti, q in zip(t, p.T, strict=True)]  # fmt: skip
    assert min(gap) >= 0.25 * (1 - 1e-6) - 1e-3  # the samples of a proven plan
    k = first_crossing(p[0] - (6 + 0.8 * t))  # abeam: a north-bound ship's starboard is east
    assert entry["side_taken"] == ("starboard" if p[1, k] > 0.5 else "port")
    assert abs(p[1, k] - 0.5) >= 3.2  # outside the keep-out's width when abeam


def test_a_vessel_is_not_ruled_without_the_option_and_bad_settings_are_422(
    base_url: str,
) -> None:
    body = request(HEAD_ON, colregs=False)
    answer = plan(base_url, body)
    assert [c["name"] for c in answer["clearance"]] == ["ship"]
    bad = request(HEAD_ON, colregs={"head_on_sector": 2.0})
    resp = httpx.post(base_url + "/plan", json=bad, timeout=60)
    assert resp.status_code == 422 and "head_on_sector" in resp.text
    bad = request({**HEAD_ON, "vessel": "yes"})
    resp = httpx.post(base_url + "/plan", json=bad, timeout=60)
    assert resp.status_code == 422 and "vessel" in resp.text


def ais_request(reports: list[Any]) -> dict[str, Any]:
    body = request(HEAD_ON)
    body["obstacles"] = []
    body["frame"] = {"origin": ORIGIN}
    body["contacts"] = [{"name": "west", "ais": reports, "clearance": 3.0}]
    body["options"]["uncertainty_factor"] = 0
    return body


def test_an_ais_contact_met_head_on_is_a_vessel_passed_port_to_port(base_url: str) -> None:
    """A ship reported by AIS on y = 1 going south (course 180) at 1 m/s."""
    reports: list[Any] = []
    for t in (-20.0, -10.0, 0.0):
        reports += report(t, 26.0 - t, 1.0, 1.0, 180.0)
    ruled = plan(base_url, ais_request(reports))
    (entry,) = ruled["colregs"]
    assert entry["encounter"] == "head_on" and entry["proven"]
    assert "track" in (entry["note"] or "")
    # abeam of the reported motion (0.2 m positions, 0.1 kn speeds: a little slack)
    assert head_on_side(ruled, 1.0 + 0.5) == "port"


@pytest.mark.parametrize(
    ("course", "speed", "at", "want", "side"),
    [
        (270.0, 2.0, lambda t: (12.0, 15.0 - 2.0 * t), "crossing_give_way", "astern"),
        (90.0, 2.0, lambda t: (12.0, -15.0 + 2.0 * t), "crossing_stand_on", None),
        (0.0, 0.8, lambda t: (6.0 + 0.8 * t, 0.5), "overtaking", "clear"),
    ],
)
def test_ais_contacts_crossing_and_overtaken(
    base_url: str, course: float, speed: float, at: Any, want: str, side: str | None
) -> None:
    reports: list[Any] = []
    for t in (-10.0, -5.0, 0.0):
        reports += report(t, *at(t), speed, course)
    body = ais_request(reports)
    body["contacts"][0]["clearance"] = 2.0 if want == "overtaking" else 3.0
    ruled = plan(base_url, body)
    (entry,) = ruled["colregs"]
    assert entry["encounter"] == want and entry["proven"]
    assert entry["side_required"] == side
    if want == "crossing_give_way":
        assert entry["side_taken"] == "astern"
        assert crossing_side(ruled, 15.0, -2.0) == "astern"  # the reported motion, here


def test_a_turning_track_is_classified_on_its_prediction(base_url: str) -> None:
    """A track that turns from west onto south, head-on to the vehicle by the time they
    meet: classified by its course at the closest approach (south), passed port to port."""
    t = [0.0, 2.0, 4.0, 6.0, 8.0, 10.0, 12.0]
    x = [24.0, 25.0, 25.0, 24.0, 18.0, 16.0, 14.0]
    y = [6.0, 4.0, 2.0, 1.0, 1.0, 1.0, 1.0]
    obstacle = {"name": "turner", "track": {"t": t, "x": x, "y": y}, "clearance": 2.0,
                "vessel": True}  # fmt: skip
    body = copy.deepcopy(request(obstacle))
    ruled = plan(base_url, body)
    (entry,) = ruled["colregs"]
    assert entry["encounter"] == "head_on" and "prediction" in entry["note"]
    assert "its course changes by" in entry["note"]
    assert entry["side_taken"] == "port" and entry["proven"]
    times, p = samples(ruled)
    k = first_crossing(p[0] - np.interp(times, t, x))  # abeam, on the reported samples
    assert p[1, k] > 1.0 + 0.5  # east of the south-bound ship: its port side


def test_the_geojson_export_carries_the_moving_keep_out(base_url: str) -> None:
    """The rule's keep-out at each exported time: the box off the south-bound ship's
    starboard side (west of it, y smaller), read back by shapely."""
    resp = httpx.post(base_url + "/export/geojson", json=request(HEAD_ON), timeout=180)
    assert resp.status_code == 200, resp.text[:300]
    features = [f for f in resp.json()["features"]
                if f["properties"].get("name") == "ship (rule 14)"]  # fmt: skip
    assert features
    for f in features:
        t = f["properties"]["t"]
        got = shapely.geometry.shape(f["geometry"])
        want = box(26 - t - 6.0, 1.0 - 9.0, 26 - t + 6.0, 1.0)
        assert got.symmetric_difference(want).area < 1e-6, (t, got.wkt)
