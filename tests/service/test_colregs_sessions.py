"""The rules of the road through /jobs and a replanning session (WS /replan) on a real server.

A session classifies each vessel once, for the mission: its rule's keep-out moves with the
vessel into every window, so a head-on ship stays head-on while it is passed (rule 17's
"until finally past and clear"), each step keeps the keep-out proven and the side scanned
here from the step's own samples stays port to port.
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterator

import httpx
import numpy as np
import pytest

from tests.service.test_colregs_http import HEAD_ON, head_on_side, request
from tests.service.test_replan_ws import (
    ReplanServer,
    open_session,
    receive,
    state_at,
)


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ReplanServer]:
    srv = ReplanServer(tmp_path_factory.mktemp("colregs"))
    try:
        yield srv
    finally:
        srv.stop()


def test_a_job_answers_the_rules(base_url: str) -> None:
    resp = httpx.post(base_url + "/jobs", json=request(HEAD_ON), timeout=30)
    assert resp.status_code == 202, resp.text
    url = base_url + resp.headers["Location"]
    deadline = time.monotonic() + 180
    while (job := httpx.get(url, timeout=10).json())["status"] in ("queued", "running"):
        assert time.monotonic() < deadline
        time.sleep(0.2)
    assert job["status"] == "done", job
    (entry,) = job["result"]["colregs"]
    assert entry["encounter"] == "head_on" and entry["side_taken"] == "port" and entry["proven"]
    assert head_on_side(job["result"]) == "port"


def test_a_session_keeps_the_head_on_encounter_while_passing(server: ReplanServer) -> None:
    body = request(HEAD_ON)
    body["options"].update(samples=801, max_wall_time=30)
    with open_session(server) as ws:
        ws.send(json.dumps({"type": "start", "request": body, "deadline": 3.0}))
        first = receive(ws, timeout=120)
        assert first["type"] == "plan" and first["status"] == "optimal", first
        (entry,) = first["colregs"]
        assert entry["encounter"] == "head_on" and entry["keep_out"] == "ship (rule 14)"
        plan, optimal = first, 0
        for seq, t in enumerate((2.0, 4.0, 6.0, 8.0), start=1):
            state = state_at(plan, t)
            state["y"] -= 0.01  # measured a little off the plan
            ws.send(json.dumps({"type": "update", "t": t, "state": state}))
            answer = receive(ws, timeout=60)
            assert answer["type"] == "plan" and answer["seq"] == seq, answer
            if answer["status"] != "optimal":
                continue
            optimal += 1
            names = {c["name"]: c for c in answer["clearance"]}
            assert names["ship (rule 14)"]["satisfied"] and names["ship"]["satisfied"]
            times = np.asarray(answer["trajectory"]["t"])
            if np.any(np.asarray(answer["trajectory"]["x"]) - (26.0 - times) > 0):
                assert head_on_side(answer) == "port", (t, answer["trajectory"]["y"][:5])
            plan = answer
        assert optimal >= 2
        ws.send(json.dumps({"type": "close"}))


def test_an_update_that_moves_a_vessel_keeps_its_encounter() -> None:
    """A session's request fixes each vessel's encounter as classified at its start: the ship
    reported later on a course that, classified afresh, would be no risk stays head-on."""
    from schemas.plan import PlanRequest
    from service.inputs.colregs import kept_encounters, vessel_rules
    from service.inputs.problems import build_problem, obstacle_motion

    req = PlanRequest.model_validate(request(HEAD_ON))
    kept = kept_encounters(req, vessel_rules(req, obstacle_motion))
    veered = {**HEAD_ON, "y": "1 + 1.5*t"}  # off to the east: far from the first guess
    fresh = req.model_copy(update={"obstacles": [req.obstacles[0].model_copy(update=veered)]})
    assert [r.classified.encounter for r in vessel_rules(fresh, obstacle_motion)] == ["none"]
    moved = kept.model_copy(update={"obstacles": fresh.obstacles})
    (rule,) = vessel_rules(moved, obstacle_motion)
    assert rule.classified.encounter == "head_on" and rule.zone is not None
    assert [ob.name for ob in build_problem(moved, check=False).obstacles] == [
        "ship", "ship (rule 14)"
    ]  # fmt: skip
