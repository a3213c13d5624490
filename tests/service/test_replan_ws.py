"""WS /replan through a real server (its own process group): every message type, the three
statuses, the skip rule, errors, access and limits, a lost worker.

The plans are checked independently of the server's own proofs: the returned trajectory is
scanned against the obstacle's law at mission times (so a window planned on the wrong time
would show), starts at the measured state and ends at the goal at the arrival time. Times are
never asserted; where a status depends on the machine (a step in a worker may or may not end
within its deadline), each status's promise is checked for what came.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import ClientConnection, connect

from tests.servers import ROOT, children_of, cmdline, free_port

KEYS = {"team-a": "a-secret-key-for-tests", "team-b": "another-secret-key-for-tests"}
STATE = ("x", "y", "psi", "u", "v", "r")
CLEARANCE = 4.0
T = 10.0


def case1(**options: Any) -> dict[str, Any]:
    body: dict[str, Any] = json.loads((ROOT / "examples" / "case1.json").read_text())
    body["method"] = "collocation"
    body["options"] = {"nodes": 100, "samples": 401, "max_wall_time": 30, **options}
    return body


class ReplanServer:
    """A uvicorn in its own session (process group), stopped by its group id."""

    def __init__(self, root: Path, **extra_env: str) -> None:
        keys = root / "keys.txt"
        keys.write_text(
            "".join(f"{k} {hashlib.sha256(v.encode()).hexdigest()}\n" for k, v in KEYS.items())
        )
        port = free_port()
        self.url = f"http://127.0.0.1:{port}"
        self.ws_url = f"ws://127.0.0.1:{port}/replan"
        env = {
            **os.environ,
            "AUVPLAN_WORKERS": "1",
            "AUVPLAN_QUEUE_SIZE": "0",
            "AUVPLAN_WARM_UP": "0",
            "AUVPLAN_CODEGEN": "off",
            "AUVPLAN_DATA_DIR": str(root / "data"),
            "AUVPLAN_API_KEYS_FILE": str(keys),
            "AUVPLAN_RATE_LIMIT": "0",
            "AUVPLAN_REPLAN_SESSIONS_PER_KEY": "2",
            "AUVPLAN_REPLAN_IDLE_TIMEOUT": "3",
            "PYTHONPATH": str(ROOT),
            "PYTHONUNBUFFERED": "1",
            **extra_env,
        }
        self.log = root / "uvicorn.log"
        with open(self.log, "a") as log:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "uvicorn", "service.main:app", "--port", str(port)],
                cwd=ROOT,
                env=env,
                stdout=log,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )
        deadline = time.monotonic() + 120
        while True:
            assert self.proc.poll() is None, self.log.read_text()[-3000:]
            try:
                if httpx.get(self.url + "/health", timeout=2).json()["status"] == "ok":
                    return
            except (httpx.HTTPError, ValueError):
                pass
            assert time.monotonic() < deadline, "server did not start"
            time.sleep(0.1)

    def stop(self) -> None:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()
        with contextlib.suppress(ProcessLookupError):  # the workers are in the same group
            os.killpg(self.proc.pid, signal.SIGKILL)

    def worker_pids(self) -> list[int]:
        return [p for p in children_of(self.proc.pid) if "spawn_main" in cmdline(p)]


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ReplanServer]:
    srv = ReplanServer(tmp_path_factory.mktemp("replan"))
    try:
        yield srv
    finally:
        srv.stop()


def open_session(server: ReplanServer, key: str | None = "team-a") -> ClientConnection:
    headers = {"Authorization": f"Bearer {KEYS[key]}"} if key else None
    return connect(server.ws_url, additional_headers=headers, proxy=None, max_size=2**24)


def receive(ws: ClientConnection, timeout: float = 60) -> dict[str, Any]:
    message: dict[str, Any] = json.loads(ws.recv(timeout=timeout))
    return message


def start(
    ws: ClientConnection, deadline: float = 2.0, keep_margin: float | None = None, **options: Any
) -> dict[str, Any]:
    message = {"type": "start", "request": case1(**options), "deadline": deadline}
    if keep_margin is not None:
        message["keep_margin"] = keep_margin
    ws.send(json.dumps(message))
    answer = receive(ws)
    assert answer["type"] == "plan" and answer["seq"] == 0, answer
    assert answer["status"] == "optimal", answer["message"]
    return answer


def state_at(plan: dict[str, Any], t: float) -> dict[str, float]:
    traj = plan["trajectory"]
    return {n: float(np.interp(t, traj["t"], traj[n])) for n in STATE}


def obstacle_at(t: np.ndarray) -> np.ndarray:
    """Case 1's obstacle (2.1 t, 11 - 2.1 t), evaluated here, not by the service."""
    return np.vstack([2.1 * t, 11 - 2.1 * t])


def assert_plan_from(answer: dict[str, Any], t: float, state: dict[str, float]) -> None:
    """A plan answer that starts at ``state`` at mission time ``t``, ends at the goal at T
    and keeps case 1's clearance at every returned sample (scanned here)."""
    traj = answer["trajectory"]
    times = np.asarray(traj["t"])
    assert times[0] == pytest.approx(t, abs=1e-9) and times[-1] == pytest.approx(T, abs=1e-9)
    assert answer["horizon"] == pytest.approx(T)
    for n in STATE:
        assert traj[n][0] == pytest.approx(state[n], abs=1e-6), n
    assert traj["x"][-1] == pytest.approx(10, abs=1e-6)
    assert traj["y"][-1] == pytest.approx(10, abs=1e-6)
    d = np.hypot(*(np.vstack([traj["x"], traj["y"]]) - obstacle_at(times)))
    assert d.min() >= CLEARANCE * (1 - 1e-6), (d.min(), times[int(np.argmin(d))])


def test_a_session_replans_from_the_measured_state(server: ReplanServer) -> None:
    with open_session(server) as ws:
        first = start(ws)
        plan = first
        for seq, t in enumerate((1.0, 2.5, 4.0, 6.0), start=1):
            state = state_at(plan, t)
            state["x"] += 0.02  # off the plan
            ws.send(json.dumps({"type": "update", "t": t, "state": state}))
            answer = receive(ws)
            assert answer["type"] == "plan" and answer["seq"] == seq and answer["t0"] == t
            assert answer["skipped"] == 0 and answer["deadline"] == 2.0
            assert answer["latency"] > 0 and answer["late"] == (answer["latency"] > 2.0)
            assert answer["status"] in ("optimal", "kept", "no_plan"), answer
            if answer["status"] == "optimal":
                assert_plan_from(answer, t, state)
                assert all(c["satisfied"] for c in answer["clearance"])
                assert answer["solver"]["intervals"] == 40  # the steps' default mesh
                plan = answer
            elif answer["status"] == "kept":  # the previous plan's remainder, sent again
                again = state_at(plan, t)
                for n in STATE:
                    assert answer["trajectory"][n][0] == pytest.approx(again[n], abs=1e-6)
            else:
                assert answer["trajectory"]["t"] == [] and answer["message"]
        assert plan is not first, "no step was optimal with a deadline of 2 s"
        ws.send(json.dumps({"type": "close"}))
        assert receive(ws) == {"type": "closed", "reason": "closed by the client"}
        with pytest.raises(ConnectionClosed):
            ws.recv(timeout=10)


def test_a_step_is_the_plan_of_its_window(server: ReplanServer) -> None:
    """A step at t is the plan of the window written as a /plan request by hand: start the
    measured state, horizon T - t, the obstacle's laws in t + t0; the same optimum (with no
    keep margin: the step keeps the clearance and no more, as the /plan does)."""
    t = 1.0
    with open_session(server) as ws:
        plan = start(ws, keep_margin=0.0)
        state = state_at(plan, t)
        state["y"] -= 0.05
        ws.send(json.dumps({"type": "update", "t": t, "state": state}))
        answer = receive(ws)
        ws.send(json.dumps({"type": "close"}))
    assert answer["status"] == "optimal", answer["message"]
    window = case1()
    window.update(start=state, horizon=T - t)
    window["obstacles"] = [
        {"name": "ob1", "x": f"2.1*(t + {t})", "y": f"11 - 2.1*(t + {t})", "clearance": 4.0}
    ]
    headers = {"Authorization": f"Bearer {KEYS['team-b']}"}
    fresh = httpx.post(server.url + "/plan", json=window, headers=headers, timeout=60).json()
    assert fresh["status"] == "optimal", fresh["message"]
    mine, theirs = answer["energy"]["objective"], fresh["energy"]["objective"]
    assert mine == pytest.approx(theirs, rel=1e-3)
    grazing = min(c["min_distance"] for c in answer["clearance"])
    assert grazing == pytest.approx(min(c["min_distance"] for c in fresh["clearance"]), abs=1e-3)


def test_only_the_newest_pending_update_is_planned(server: ReplanServer) -> None:
    with open_session(server) as ws:
        ws.send(json.dumps({"type": "start", "request": case1(), "deadline": 2.0}))
        for t in (0.5, 0.6, 0.7):  # sent while the start is planned (seconds)
            state = {"x": 2.0 * t / 1.4, "y": 2.0 * t / 1.4}
            ws.send(json.dumps({"type": "update", "t": t, "state": state}))
        assert receive(ws)["seq"] == 0
        answer = receive(ws)
        assert (answer["seq"], answer["t0"], answer["skipped"]) == (1, 0.7, 2)
        ws.send(json.dumps({"type": "close"}))
        assert receive(ws)["type"] == "closed"  # nothing else was answered


def occupy_the_worker(server: ReplanServer) -> threading.Thread:
    """A POST /plan that holds the one worker for seconds (an NLP of a new size to build),
    started and seen in flight before this returns; the steps then find the pool full."""
    body = case1(nodes=1700, max_starts=1, max_wall_time=5)
    headers = {"Authorization": f"Bearer {KEYS['team-b']}"}

    def post() -> None:
        httpx.post(server.url + "/plan", json=body, headers=headers, timeout=60)

    thread = threading.Thread(target=post)
    thread.start()
    while httpx.get(server.url + "/health").json()["in_flight"] < 1:
        time.sleep(0.01)
    return thread


def test_kept_and_no_plan_when_no_worker_can_plan(server: ReplanServer) -> None:
    with open_session(server) as ws:
        plan = start(ws, keep_margin=0.0)  # the session's plan is then the start plan
        busy = occupy_the_worker(server)
        try:
            t = 6.0  # far from the obstacle: the remainder is proven with room to spare
            state = state_at(plan, t)
            state["y"] += 0.01
            ws.send(json.dumps({"type": "update", "t": t, "state": state}))
            kept = receive(ws)
            assert kept["status"] == "kept", kept["message"]
            assert "busy" in kept["message"]
            assert kept["solver"]["kept_offset"] == pytest.approx(0.01, rel=1e-6)
            again = state_at(plan, t)
            for n in STATE:
                assert kept["trajectory"][n][0] == pytest.approx(again[n], abs=1e-6)
            times = np.asarray(kept["trajectory"]["t"])
            for n in STATE:  # the same path as before, from t on
                before = np.interp(times, plan["trajectory"]["t"], plan["trajectory"][n])
                assert np.max(np.abs(np.asarray(kept["trajectory"][n]) - before)) < 1e-3
            assert all(c["required"] == pytest.approx(CLEARANCE + 0.01) for c in kept["clearance"])
            # a new goal: the remainder ends elsewhere, so nothing can be kept
            goal = {"x": 10.5, "y": 10, "psi": 0, "u": 0, "v": 0, "r": 0}
            ws.send(json.dumps({"type": "update", "t": 6.5, "state": state, "goal": goal}))
            none = receive(ws)
            assert none["status"] == "no_plan" and none["trajectory"]["t"] == []
            assert "goal" in none["message"] and "busy" in none["message"]
            ws.send(json.dumps({"type": "close"}))
            assert receive(ws)["type"] == "closed"
        finally:
            busy.join()


def test_errors_leave_the_session_open_and_unchanged(server: ReplanServer) -> None:
    with open_session(server) as ws:
        for text, where in (
            ("not json", "not valid JSON"),
            (json.dumps({"type": "bogus"}), "type: "),
            (json.dumps({"kind": "update"}), "type: "),
            (json.dumps({"type": "update", "t": 1, "state": {"x": 0, "y": 0}}), "start"),
        ):
            ws.send(text)
            answer = receive(ws)
            assert answer["type"] == "error" and where in answer["detail"], answer
        for change, where in (
            ({"method": "indirect"}, "request.method: "),
            ({"horizon": {"min": 8, "max": 12}}, "request.horizon: "),
            ({"goal": {"x": 21, "y": -9}}, "request.goal: "),  # in the keep-out at T
        ):
            ws.send(json.dumps({"type": "start", "request": {**case1(), **change}}))
            answer = receive(ws)
            assert answer["type"] == "error" and answer["detail"].startswith(where), answer
        plan = start(ws)  # a start that failed leaves the session to start
        ws.send(json.dumps({"type": "start", "request": case1()}))
        assert "started already" in receive(ws)["detail"]
        state = state_at(plan, 1.0)
        bad: list[tuple[dict[str, Any], str]] = [
            ({"t": 1.0, "state": {**state, "u": "fast"}}, "state.u"),
            ({"t": 1.0, "state": state, "obstacles": [{"x": "2.1*t +", "y": 0, "clearance": 4}]},
             "obstacles[0].x"),
            ({"t": 1.0, "state": state, "goal": {"x": 21, "y": -9}}, "goal"),  # in the keep-out
            ({"t": 12.0, "state": state}, "t"),  # past the arrival time
        ]  # fmt: skip
        for update, where in bad:
            ws.send(json.dumps({"type": "update", **update}))
            answer = receive(ws)
            assert answer["type"] == "error", answer
            assert answer["detail"].startswith(where), answer["detail"]
        # the session is on its last plan and its obstacle: a valid update plans against it
        ws.send(json.dumps({"type": "update", "t": 1.0, "state": state}))
        answer = receive(ws)
        assert answer["seq"] == 1 and answer["status"] in ("optimal", "kept"), answer["message"]
        assert_plan_from(answer, 1.0, state)
        ws.send(json.dumps({"type": "update", "t": 0.5, "state": state}))
        assert receive(ws)["detail"].startswith("t: expected t >= 1")
        # the measured state inside the keep-out: no plan, and the client is told why
        inside = {**state_at(plan, 2.0), "x": 4.2, "y": 6.8}
        ws.send(json.dumps({"type": "update", "t": 2.0, "state": inside}))
        answer = receive(ws)
        assert answer["status"] == "no_plan" and "keep-out" in answer["message"]
        ws.send(json.dumps({"type": "close"}))


def test_a_replaced_obstacle_is_planned_around(server: ReplanServer) -> None:
    with open_session(server) as ws:
        plan = start(ws)
        t = 1.0
        state = state_at(plan, t)
        moved = [{"name": "ob1", "x": "2.1*t", "y": "10.5 - 2.1*t", "clearance": CLEARANCE}]
        ws.send(json.dumps({"type": "update", "t": t, "state": state, "obstacles": moved}))
        answer = receive(ws)
        assert answer["status"] in ("optimal", "kept", "no_plan"), answer["message"]
        if answer["status"] == "no_plan":
            assert answer["trajectory"]["t"] == [] and answer["message"]
        else:  # clear of the moved obstacle (scanned here), whichever plan it is
            traj = answer["trajectory"]
            times = np.asarray(traj["t"])
            centre = np.vstack([2.1 * times, 10.5 - 2.1 * times])
            d = np.hypot(*(np.vstack([traj["x"], traj["y"]]) - centre))
            assert d.min() >= CLEARANCE * (1 - 1e-6)
        ws.send(json.dumps({"type": "close"}))


def test_access_and_limits(server: ReplanServer) -> None:
    for key in (None, "wrong"):
        headers = {"Authorization": f"Bearer {key}"} if key else None
        with connect(server.ws_url, additional_headers=headers, proxy=None) as ws:
            if key is None:
                ws.send(json.dumps({"type": "start", "request": case1()}))
            answer = receive(ws)
            assert answer["type"] == "error" and "key" in answer["detail"]
            with pytest.raises(ConnectionClosed) as closed:
                ws.recv(timeout=10)
            assert closed.value.rcvd is not None and closed.value.rcvd.code == 1008
    with connect(server.ws_url, proxy=None) as ws:  # a browser: the key as the first message
        ws.send(json.dumps({"type": "auth", "key": KEYS["team-b"]}))
        ws.send(json.dumps({"type": "close"}))
        assert receive(ws)["type"] == "closed"
    with open_session(server) as one, open_session(server) as two:
        with open_session(server) as three:  # the limit is 2 sessions per key
            answer = receive(three)
            assert answer["type"] == "error" and "2 replanning sessions" in answer["detail"]
            with pytest.raises(ConnectionClosed) as closed:
                three.recv(timeout=10)
            assert closed.value.rcvd is not None and closed.value.rcvd.code == 1013
        with open_session(server, "team-b") as other:  # another key is not affected
            other.send(json.dumps({"type": "close"}))
            assert receive(other)["type"] == "closed"
        for ws in (one, two):
            ws.send(json.dumps({"type": "close"}))
            assert receive(ws)["type"] == "closed"
    with open_session(server) as ws:  # the sessions closed: the key may open one again
        ws.send(json.dumps({"type": "close"}))
        assert receive(ws)["type"] == "closed"


def test_an_idle_session_is_closed(server: ReplanServer) -> None:
    with open_session(server) as ws:
        answer = receive(ws, timeout=30)  # the setting is 3 s
        assert answer == {"type": "closed", "reason": "idle: no message for 3 s"}
        with pytest.raises(ConnectionClosed):
            ws.recv(timeout=10)


def test_a_session_goes_on_when_its_worker_dies(server: ReplanServer) -> None:
    with open_session(server) as ws:
        plan = start(ws)
        for pid in server.worker_pids():
            os.kill(pid, signal.SIGKILL)
        statuses = []
        for k in range(80):  # a fresh worker starts (seconds); then the steps are planned
            t = 1.0 + 0.1 * k
            state = state_at(plan, t)
            ws.send(json.dumps({"type": "update", "t": t, "state": state}))
            answer = receive(ws)
            assert answer["type"] == "plan", answer  # never an error
            statuses.append(answer["status"])
            if answer["status"] == "optimal":
                assert_plan_from(answer, t, state)
                break
            time.sleep(0.2)
        assert statuses[-1] == "optimal", statuses
        ws.send(json.dumps({"type": "close"}))
