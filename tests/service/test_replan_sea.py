"""WS /replan at sea, through a real server with two workers: an uncertain track's widening
kept in every step, a session on a chart that replans, no answer that hides its lateness in
a flood, ``kept`` proven from the plan's stored certificate, a measured state out of range
refused as a start is.

The distances are scanned on the answers' own samples against the obstacles' raw data
(independent of the server's certificate). Times are asserted only where the defect is a
time: an answer that reached the client well past its deadline must say ``late``.
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from tests.servers import ROOT
from tests.service.test_replan_ws import (
    STATE,
    ReplanServer,
    case1,
    open_session,
    receive,
    state_at,
)

SIGMA, K, CLEARANCE = 0.5, 2.0, 4.0


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ReplanServer]:
    srv = ReplanServer(
        tmp_path_factory.mktemp("replan-sea"), AUVPLAN_WORKERS="2", AUVPLAN_QUEUE_SIZE="2"
    )
    try:
        yield srv
    finally:
        srv.stop()


def begin(ws: Any, request: dict[str, Any], deadline: float, **extra: Any) -> dict[str, Any]:
    ws.send(json.dumps({"type": "start", "request": request, "deadline": deadline, **extra}))
    answer = receive(ws, timeout=120)
    assert answer["type"] == "plan" and answer["status"] == "optimal", answer.get("message")
    return answer


def uncertain_case1() -> dict[str, Any]:
    body = case1()
    t = np.linspace(0.0, 12.0, 25)
    track = {"t": t.tolist(), "x": (2.1 * t).tolist(), "y": (11 - 2.1 * t).tolist()}
    track["sigma"] = [SIGMA] * t.size
    body["obstacles"] = [{"name": "ob1", "track": track, "clearance": CLEARANCE}]
    body["options"]["uncertainty_factor"] = K
    return body


def scanned(answer: dict[str, Any]) -> float:
    """The least distance of the answer's samples from case 1's centre, less the widening."""
    tr = answer["trajectory"]
    t = np.asarray(tr["t"])
    centre = np.vstack([2.1 * t, 11 - 2.1 * t])
    return float(np.min(np.hypot(np.asarray(tr["x"]) - centre[0], np.asarray(tr["y"]) - centre[1])))


def test_an_uncertain_tracks_widening_is_kept_in_every_step(server: ReplanServer) -> None:
    required = CLEARANCE + K * SIGMA
    with open_session(server) as ws:
        plan = begin(ws, uncertain_case1(), 2.0)
        assert plan["clearance"][0]["required"] == pytest.approx(required)
        assert scanned(plan) >= required * (1 - 1e-6)
        statuses = []
        for t in (0.5, 1.0, 1.5, 2.0, 2.5, 3.0):
            state = state_at(plan, t)
            ws.send(json.dumps({"type": "update", "t": t, "state": state}))
            answer = receive(ws)
            statuses.append(answer["status"])
            if answer["status"] not in ("optimal", "kept"):
                continue
            plan = answer
            assert answer["clearance"][0]["required"] >= required * (1 - 1e-9), answer
            assert scanned(answer) >= required * (1 - 1e-6), (t, scanned(answer))
        ws.send(json.dumps({"type": "close"}))
    assert statuses.count("optimal") >= 3, statuses


def test_a_session_on_a_chart_replans(server: ReplanServer) -> None:
    body = json.loads((ROOT / "examples" / "harbour.json").read_text())
    body["method"] = "collocation"
    deadline = 0.5
    rng = np.random.default_rng(7)
    with open_session(server) as ws:
        plan = begin(ws, body, deadline)
        statuses = []
        for t in (4.0, 8.0, 12.0, 16.0, 20.0, 24.0):
            state = state_at(plan, t)
            state["x"] += float(rng.normal(0, 0.01))
            state["y"] += float(rng.normal(0, 0.01))
            sent = time.monotonic()
            ws.send(json.dumps({"type": "update", "t": t, "state": state}))
            answer = receive(ws)
            seen = time.monotonic() - sent
            statuses.append(answer["status"])
            assert not answer["late"] and answer["latency"] <= deadline, answer["latency"]
            assert seen <= deadline + 0.25, seen
            if answer["status"] in ("optimal", "kept"):
                plan = answer
                assert all(c["satisfied"] for c in answer["clearance"]), answer["clearance"]
                assert {c["name"] for c in answer["clearance"]} >= {"vessel", "pier", "region"}
            time.sleep(max(0.0, 1.0 - seen))
        ws.send(json.dumps({"type": "close"}))
    assert sum(s in ("optimal", "kept") for s in statuses) >= 4, statuses


def test_a_flood_of_updates_is_answered_with_honest_lateness(server: ReplanServer) -> None:
    deadline, updates = 0.1, 200
    with open_session(server) as ws:
        plan = begin(ws, case1(), deadline)
        answers: list[tuple[float, dict[str, Any]]] = []

        def read() -> None:
            while True:
                answer = receive(ws, timeout=30)
                answers.append((time.monotonic(), answer))
                if answer.get("type") == "closed":
                    return

        reader = threading.Thread(target=read)
        reader.start()
        sent: dict[float, float] = {}
        for k in range(updates):
            t = round(0.02 * (k + 1), 6)
            state = state_at(plan, t)
            sent[t] = time.monotonic()
            ws.send(json.dumps({"type": "update", "t": t, "state": state}))
        deadline_at = time.monotonic() + 60
        while time.monotonic() < deadline_at:
            plans = [a for _, a in answers if a.get("type") == "plan"]
            if sum(1 + a["skipped"] for a in plans) >= updates:
                break
            time.sleep(0.05)
        ws.send(json.dumps({"type": "close"}))
        reader.join(timeout=30)
    plans = [(at, a) for at, a in answers if a.get("type") == "plan"]
    assert sum(1 + a["skipped"] for _, a in plans) == updates
    for at, a in plans:
        seen = at - sent[a["t0"]]
        assert a["late"] == (a["latency"] > deadline), a
        assert a["latency"] <= seen + 1e-3  # it cannot have waited longer than the client
        if seen > deadline + 0.05:  # reached the client well past its deadline
            assert a["late"], (seen, a["latency"])


def test_kept_is_proven_from_the_plans_stored_certificate(server: ReplanServer) -> None:
    """Steps on a fine mesh cannot end within a 30 ms deadline: the update measured exactly
    on the start plan (at one of its samples) is kept, proven from the stored certificate of
    the start plan (no new branch and bound)."""
    body = case1()
    with open_session(server) as ws:
        plan = begin(ws, body, 0.03, step_nodes=600, keep_margin=0.0)
        k = 240  # t = 6 s, past the closest approach
        t = plan["trajectory"]["t"][k]
        state = {n: plan["trajectory"][n][k] for n in STATE}
        ws.send(json.dumps({"type": "update", "t": t, "state": state}))
        answer = receive(ws)
        ws.send(json.dumps({"type": "close"}))
    assert answer["status"] == "kept", answer["message"]
    assert answer["solver"]["kept_reused_proofs"] == 1
    assert answer["clearance"][0]["satisfied"] and answer["clearance"][0]["proven"]
    assert scanned(answer) >= CLEARANCE * (1 - 1e-6)
    assert not answer["late"]


def test_a_measured_state_out_of_range_is_refused(server: ReplanServer) -> None:
    with open_session(server) as ws:
        plan = begin(ws, case1(), 2.0)
        on_plan = state_at(plan, 1.0)
        for field, value in (("x", 1e308), ("u", 1e308)):
            ws.send(json.dumps({"type": "update", "t": 1.0, "state": {**on_plan, field: value}}))
            answer = receive(ws)
            assert answer["type"] == "error", answer
            assert answer["detail"].startswith(f"state.{field}: 1e+308 exceeds the limit"), answer
            assert "AUVPLAN_MAX_MAGNITUDE" in answer["detail"]
        chart = {k: v for k, v in on_plan.items() if k not in ("x", "y")}
        ws.send(
            json.dumps({"type": "update", "t": 1.0, "state": {**chart, "lat": 59.9, "lon": 10.7}})
        )
        answer = receive(ws)
        assert answer["type"] == "error", answer
        assert answer["detail"].startswith("state: a position in lat/lon needs a frame"), answer
        ws.send(json.dumps({"type": "update", "t": 1.0, "state": on_plan}))
        answer = receive(ws)
        ws.send(json.dumps({"type": "close"}))
    assert answer["type"] == "plan" and answer["status"] in ("optimal", "kept"), answer
