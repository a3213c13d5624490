"""A fleet's replanning session (WS /replan) on a real server: the fleet planned at the start,
then every update answered for every vehicle and proven as a whole.

Each ``optimal`` step is checked here, independently of its certificate: every vehicle's plan
starts at its measured (or planned) state at t and ends at its goal at T, every pair's
distance scanned on the answer's own samples never below the separation, each vehicle's
controls integrated again by the tests' own model (solve_ivp) follow its trajectory. A
``kept`` answer's remainders are scanned the same way with the separation and both offsets.
"""

from __future__ import annotations

import itertools
import json
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from tests.currents import still_water
from tests.service.test_currents_http import resimulated_gap
from tests.service.test_replan_ws import ReplanServer, open_session, receive, state_at

SEPARATION = 3.0


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ReplanServer]:
    # the checks between updates (re-integrating every vehicle) may take longer than the
    # module server's idle limit of 3 s on a loaded machine
    srv = ReplanServer(tmp_path_factory.mktemp("fleet-replan"), AUVPLAN_REPLAN_IDLE_TIMEOUT="60")
    try:
        yield srv
    finally:
        srv.stop()


def swap() -> dict[str, Any]:
    """Two vehicles swapping places on a diagonal: alone they meet in the middle."""
    return {
        "vehicles": [
            {"name": "a", "start": {"x": 0, "y": 0}, "goal": {"x": 10, "y": 10}},
            {"name": "b", "start": {"x": 10, "y": 10}, "goal": {"x": 0, "y": 0}},
        ],
        "separation": SEPARATION,
        "horizon": 10.0,
        "scheme": "prioritized",
        "options": {"samples": 401, "max_wall_time": 60},
    }


def plans(answer: dict[str, Any]) -> dict[str, dict[str, Any]]:
    return {v["name"]: v["plan"] for v in answer["vehicles"]}


def least_distance(answer: dict[str, Any]) -> float:
    """The pairs' least distance over the answer's samples (each vehicle's own times,
    interpolated onto the union of them)."""
    ps = list(plans(answer).values())
    times = np.unique(np.concatenate([p["trajectory"]["t"] for p in ps]))
    pos = []
    for p in ps:
        tr = p["trajectory"]
        pos.append(
            np.vstack([np.interp(times, tr["t"], tr["x"]), np.interp(times, tr["t"], tr["y"])])
        )
    return min(
        float(np.min(np.hypot(*(pos[i] - pos[j]))))
        for i, j in itertools.combinations(range(len(pos)), 2)
    )


def assert_step(answer: dict[str, Any], t: float, measured: dict[str, dict[str, float]]) -> None:
    """An ``optimal`` step: from the measured states at t to the goals at T, apart, followed."""
    assert answer["status"] == "optimal", answer["message"]
    goals = {"a": (10.0, 10.0), "b": (0.0, 0.0)}
    for name, plan in plans(answer).items():
        tr = plan["trajectory"]
        assert tr["t"][0] == pytest.approx(t) and tr["t"][-1] == pytest.approx(10.0)
        assert (tr["x"][0], tr["y"][0]) == pytest.approx(
            (measured[name]["x"], measured[name]["y"]), abs=1e-6
        )
        assert (tr["x"][-1], tr["y"][-1]) == pytest.approx(goals[name], abs=1e-5)
        assert resimulated_gap(plan, still_water) < 1e-3, name
    assert least_distance(answer) >= SEPARATION * (1 - 1e-6)
    (pair,) = answer["pairs"]
    assert pair["satisfied"] and pair["lower_bound"] >= SEPARATION * (1 - 1e-6)
    assert answer["closest"]["vehicles"] == ["a", "b"]
    assert t <= answer["closest"]["at_time"] <= 10.0


def test_a_fleet_session_replans_every_vehicle_and_proves_the_pairs(
    server: ReplanServer,
) -> None:
    with open_session(server) as ws:
        ws.send(json.dumps({"type": "start", "request": swap(), "deadline": 5.0}))
        first = receive(ws, timeout=180)
        assert first["type"] == "plan" and first["seq"] == 0, first
        assert first["status"] == "optimal" and first["scheme"] == "prioritized", first["message"]
        assert [v["name"] for v in first["vehicles"]] == ["a", "b"]
        last, optimal = first, 0
        for seq, t in enumerate((2.0, 4.0, 6.0), start=1):
            current = {v["name"]: v["plan"] for v in last["vehicles"]}
            measured = {n: state_at(p, t) for n, p in current.items()}
            measured["a"]["y"] += 0.02  # a is measured a little off its plan
            given = [{"name": "a", "state": measured["a"]}]
            if seq != 2:  # the second update leaves b to its plan
                given.append({"name": "b", "state": measured["b"]})
            ws.send(json.dumps({"type": "update", "t": t, "vehicles": given}))
            answer = receive(ws, timeout=120)
            assert answer["type"] == "plan" and answer["seq"] == seq, answer
            assert answer["status"] in ("optimal", "kept"), answer["message"]
            assert answer["late"] == (answer["latency"] > 5.0) and answer["deadline"] == 5.0
            if answer["status"] == "optimal":
                assert_step(answer, t, measured)
                optimal += 1
                last = answer
            else:
                assert least_distance(answer) >= SEPARATION * (1 - 1e-6)
        assert optimal >= 2
        ws.send(json.dumps({"type": "close"}))


def test_a_fleet_update_names_what_is_wrong(server: ReplanServer) -> None:
    with open_session(server) as ws:
        ws.send(json.dumps({"type": "start", "request": swap(), "deadline": 5.0}))
        first = receive(ws, timeout=180)
        assert first["status"] == "optimal", first["message"]
        cases = [
            ({"t": 1, "state": {"x": 0, "y": 0}}, "state: this session plans a fleet"),
            ({"t": 1, "vehicles": [{"name": "c", "state": {"x": 0, "y": 0}}]},
             "vehicles[0].name: no vehicle is named 'c'"),
            ({"t": 1, "vehicles": [{"name": "a", "state": {"x": 1, "y": 1}},
                                    {"name": "a", "state": {"x": 1, "y": 1}}]},
             "vehicles.1.name: 'a' is given twice"),
            ({"t": 11, "vehicles": []}, "t: expected a time in [0, 10)"),
            ({"t": 1, "vehicles": [{"name": "b", "state": {"x": 1e9, "y": 1}}]},
             "vehicles[0].state.x: "),
            ({"t": 1, "vehicles": [], "obstacles": [{"x": "t +", "y": "1", "clearance": 1}]},
             "obstacles[0].x: "),
        ]  # fmt: skip
        for update, expected in cases:
            ws.send(json.dumps({"type": "update", **update}))
            answer = receive(ws, timeout=60)
            assert answer["type"] == "error" and expected in answer["detail"], (update, answer)
        # measured closer than the separation: what is known stands, nothing is planned
        near = [
            {"name": "a", "state": {"x": 5, "y": 5}},
            {"name": "b", "state": {"x": 6, "y": 5}},
        ]
        ws.send(json.dumps({"type": "update", "t": 1.0, "vehicles": near}))
        answer = receive(ws, timeout=60)
        assert answer["type"] == "plan" and answer["status"] == "no_plan", answer
        assert "'a' and 'b' are 1 m apart" in answer["message"]
        assert [v["plan"] for v in answer["vehicles"]] == [None, None]
        # a new obstacle where b is measured: no plan, and the obstacle stands for the next
        b = state_at(plans(first)["b"], 2.0)
        rock = {"name": "rock", "x": str(b["x"]), "y": str(b["y"]), "clearance": 0.5}
        given = [{"name": "b", "state": b}]
        ws.send(json.dumps({"type": "update", "t": 2.0, "vehicles": given, "obstacles": [rock]}))
        answer = receive(ws, timeout=60)
        assert answer["status"] == "no_plan", answer
        assert answer["message"].startswith("the measured state at t = 2 s: vehicle 'b'")
        given = [{"name": "b", "state": {**b, "x": b["x"] + 1.0}}]
        ws.send(json.dumps({"type": "update", "t": 2.5, "vehicles": given}))
        answer = receive(ws, timeout=60)
        assert answer["type"] == "plan", answer
        if answer["status"] == "optimal":
            names = [c["name"] for c in plans(answer)["b"]["clearance"]]
            assert names[0] == "rock", names
        ws.send(json.dumps({"type": "close"}))


def test_a_single_session_refuses_a_fleets_update(server: ReplanServer) -> None:
    from tests.service.test_replan_ws import start

    with open_session(server) as ws:
        start(ws)
        update = {
            "type": "update",
            "t": 1.0,
            "vehicles": [{"name": "a", "state": {"x": 0, "y": 0}}],
        }
        ws.send(json.dumps(update))
        answer = receive(ws, timeout=60)
        assert answer["type"] == "error" and "this session plans one vehicle" in answer["detail"]
        ws.send(json.dumps({"type": "close"}))


def test_a_fleet_start_with_a_bad_request_is_an_error_naming_the_field(
    server: ReplanServer,
) -> None:
    body = swap()
    body["vehicles"][1]["start"] = {"x": 1, "y": 1}  # 1.41 m from a's: closer than 3 m
    with open_session(server) as ws:
        ws.send(json.dumps({"type": "start", "request": body, "deadline": 5.0}))
        answer = receive(ws, timeout=60)
        assert answer["type"] == "error", answer
        assert answer["detail"].startswith("request.vehicles[1].start: vehicles 'a' and 'b'")
        body = swap()
        del body["horizon"]
        ws.send(json.dumps({"type": "start", "request": body, "deadline": 5.0}))
        answer = receive(ws, timeout=60)
        assert answer["type"] == "error" and "request.horizon: Field required" in answer["detail"]
        ws.send(json.dumps({"type": "close"}))


def test_a_fleet_session_is_resumed_on_a_new_connection(server: ReplanServer) -> None:
    with open_session(server) as ws:
        ws.send(json.dumps({"type": "start", "request": swap(), "deadline": 5.0}))
        first = receive(ws, timeout=180)
        assert first["status"] == "optimal", first["message"]
        states = [{"name": n, "state": state_at(p, 2.0)} for n, p in plans(first).items()]
        ws.send(json.dumps({"type": "update", "t": 2.0, "vehicles": states}))
        step = receive(ws, timeout=60)
        assert step["seq"] == 1 and step["status"] in ("optimal", "kept"), step["message"]
    time.sleep(0.5)  # the record of the last answer is written beside it
    with open_session(server) as ws:  # the connection dropped: a new one resumes
        ws.send(json.dumps({"type": "resume", "session": first["session"]}))
        resumed = receive(ws, timeout=180)
        assert resumed["type"] == "resumed" and resumed["seq"] == 1 and resumed["t0"] == 2.0
        assert resumed["last"]["vehicles"] == json.loads(json.dumps(step["vehicles"]))
        ws.send(json.dumps({"type": "update", "t": 1.0, "vehicles": []}))
        early = receive(ws, timeout=60)
        assert early["type"] == "error" and "t: expected t >= 2 s" in early["detail"]
        states = [{"name": n, "state": state_at(p, 4.0)} for n, p in plans(step).items()]
        ws.send(json.dumps({"type": "update", "t": 4.0, "vehicles": states}))
        again = receive(ws, timeout=60)
        assert again["seq"] == 2 and again["status"] == "optimal", again["message"]
        assert_step(again, 4.0, {s["name"]: s["state"] for s in states})
        ws.send(json.dumps({"type": "close"}))


def test_a_vehicle_that_has_arrived_holds_its_goal_while_the_others_go_on(
    server: ReplanServer,
) -> None:
    body = swap()
    body["vehicles"][0]["horizon"] = 8.0  # a arrives at 8 s, b at 10 s
    with open_session(server) as ws:
        ws.send(json.dumps({"type": "start", "request": body, "deadline": 5.0}))
        first = receive(ws, timeout=180)
        assert first["status"] == "optimal", first["message"]
        states = {n: state_at(p, 9.0) for n, p in plans(first).items()}
        assert (states["a"]["x"], states["a"]["y"]) == pytest.approx((10.0, 10.0), abs=1e-6)
        given = [{"name": n, "state": s} for n, s in states.items()]
        ws.send(json.dumps({"type": "update", "t": 9.0, "vehicles": given}))
        answer = receive(ws, timeout=60)
        assert answer["status"] == "optimal", answer["message"]
        a = plans(answer)["a"]["trajectory"]
        assert a["t"][0] == 9.0 and a["t"][-1] == pytest.approx(10.0)  # held to the last arrival
        assert np.max(np.hypot(np.asarray(a["x"]) - 10, np.asarray(a["y"]) - 10)) < 1e-3
        assert least_distance(answer) >= SEPARATION * (1 - 1e-6)
        ws.send(json.dumps({"type": "update", "t": 10.0, "vehicles": []}))
        late = receive(ws, timeout=60)
        assert late["type"] == "error" and late["detail"].startswith(
            "t: expected a time in [0, 10)"
        )
        ws.send(json.dumps({"type": "close"}))


def test_a_fleet_planned_jointly_steps_from_its_joint_plans(server: ReplanServer) -> None:
    body = swap()
    body["scheme"] = "joint"
    with open_session(server) as ws:
        ws.send(json.dumps({"type": "start", "request": body, "deadline": 5.0}))
        first = receive(ws, timeout=180)
        assert first["status"] == "optimal" and first["scheme"] == "joint", first["message"]
        measured = {n: state_at(p, 2.0) for n, p in plans(first).items()}
        given = [{"name": n, "state": s} for n, s in measured.items()]
        ws.send(json.dumps({"type": "update", "t": 2.0, "vehicles": given}))
        answer = receive(ws, timeout=60)
        assert_step(answer, 2.0, measured)
        for v in answer["vehicles"]:  # each from its part of the joint plan, not a cold start
            assert v["plan"]["solver"]["warm_start"].startswith("previous plan"), v["plan"][
                "solver"
            ]
        ws.send(json.dumps({"type": "close"}))
