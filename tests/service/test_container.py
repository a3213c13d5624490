"""The service as docker-compose.yml runs it (scripts/containers/test.sh sets the variables):
the image's own HEALTHCHECK, a job run on the Dask worker container, the indirect method on
the shooting functions compiled into the image (which has no compiler), and the API container
killed (SIGKILL) with a job acknowledged, started again on the same data volume, the job
finishing. Skipped unless AUVPLAN_BASE_URL, AUVPLAN_CONTAINER_ENGINE and
AUVPLAN_COMPOSE_PROJECT name the containers."""

from __future__ import annotations

import json
import os
import subprocess
import time
from typing import Any

import httpx
import numpy as np
import pytest

from tests.problems import example

ENGINE = os.environ.get("AUVPLAN_CONTAINER_ENGINE", "")
PROJECT = os.environ.get("AUVPLAN_COMPOSE_PROJECT", "")
pytestmark = pytest.mark.skipif(
    not (ENGINE and PROJECT and os.environ.get("AUVPLAN_BASE_URL")),
    reason="needs the service in containers (make container-test)",
)

# Run inside the API container: which workers the scheduler has, and the job keys each one's
# state machine has seen (the service submits each job as a task keyed 'auvplan-job-...').
WORKER_KEYS = """
import json
from distributed import Client
with Client("tcp://dask-scheduler:8786", timeout=30) as c:
    names = {a: w["name"] for a, w in c.scheduler_info()["workers"].items()}
    keys = c.run(lambda dask_worker: sorted({str(e[0]) for e in dask_worker.state.log
                                             if str(e[0]).startswith("auvplan-job-")}))
print(json.dumps({names[a]: k for a, k in keys.items()}))
"""


def engine(*args: str, timeout: float = 120) -> str:
    out = subprocess.run(
        [ENGINE, *args], capture_output=True, text=True, timeout=timeout, check=False
    )
    assert out.returncode == 0, f"{ENGINE} {' '.join(args)}: {out.stderr[-2000:]}"
    return out.stdout


def container(service: str) -> str:
    """The id of the compose service's container."""
    ids = engine(
        "ps",
        "-aq",
        "--filter",
        f"label=com.docker.compose.project={PROJECT}",
        "--filter",
        f"label=com.docker.compose.service={service}",
    ).split()
    assert len(ids) == 1, f"{service}: containers {ids}"
    return ids[0]


def health_status(cid: str) -> str:
    return engine("inspect", "--format", "{{.State.Health.Status}}", cid).strip()


def wait_healthy(url: str, timeout: float = 240) -> None:
    deadline = time.monotonic() + timeout
    while True:
        try:
            if httpx.get(url + "/health", timeout=3).json()["status"] == "ok":
                return
        except (httpx.HTTPError, ValueError):
            pass
        assert time.monotonic() < deadline, "the API did not come back"
        time.sleep(0.5)


def wait_done(url: str, job_id: str, timeout: float = 300) -> dict[str, Any]:
    deadline = time.monotonic() + timeout
    while True:
        job: dict[str, Any] = httpx.get(f"{url}/jobs/{job_id}", timeout=10).json()
        if job["status"] in ("done", "failed", "cancelled"):
            return job
        assert time.monotonic() < deadline, f"job {job_id} still {job['status']}"
        time.sleep(0.5)


def quick() -> dict[str, Any]:
    body = example("case1")
    body["method"] = "collocation"
    body["options"] = {**body["options"], "nodes": 30, "samples": 51}
    return body


def worker_keys() -> dict[str, list[str]]:
    keys: dict[str, list[str]] = json.loads(
        engine("exec", container("auvplan"), "python", "-c", WORKER_KEYS)
    )
    return keys


def test_healthy_by_the_images_own_healthcheck() -> None:
    cid = container("auvplan")
    check = json.loads(engine("inspect", "--format", "{{json .Config.Healthcheck}}", cid))
    assert "/health" in " ".join(check["Test"]), check  # the Dockerfile's, not the compose file's
    if ENGINE == "podman":
        # podman runs the checks from systemd timers; without systemd, run the image's check
        engine("healthcheck", "run", cid)
    deadline = time.monotonic() + 120
    while health_status(cid) != "healthy":
        assert time.monotonic() < deadline, health_status(cid)
        time.sleep(1)


def test_a_job_runs_on_the_dask_worker_container(base_url: str) -> None:
    before = worker_keys()
    assert list(before) == ["dask-worker"], before  # the worker container is the only worker
    resp = httpx.post(f"{base_url}/jobs", json=quick(), timeout=30)
    assert resp.status_code == 202, resp.text
    job = wait_done(base_url, resp.json()["id"])
    assert job["status"] == "done", job
    assert job["result"]["status"] == "optimal", job["result"]["status"]
    after = worker_keys()
    assert len(set(after["dask-worker"]) - set(before["dask-worker"])) == 1, (before, after)


def test_the_indirect_method_runs_on_the_libraries_compiled_into_the_image(base_url: str) -> None:
    cid = container("auvplan")
    # no compiler in the image: compiled functions in use can only be the image's libraries
    compilers = engine("exec", cid, "sh", "-c", "command -v gcc cc c99 || true")
    assert compilers.strip() == "", compilers
    owners = engine("exec", cid, "sh", "-c", 'stat -c "%u %n" "$AUVPLAN_CACHE_DIR"/codegen/*.so')
    libraries = [line.split() for line in owners.splitlines()]
    assert len(libraries) == 6 and all(uid == "10001" for uid, _ in libraries), owners
    body = example("case1")
    assert body["method"] == "both"
    resp = httpx.post(f"{base_url}/plan", json=body, timeout=120)
    assert resp.status_code == 200, resp.text
    plan = resp.json()
    assert plan["status"] == "optimal", plan["message"]
    indirect = plan["solver"]["indirect"]
    assert indirect["status"] == "optimal", indirect["message"]
    assert indirect["codegen"] is True, indirect
    cross = plan["cross_check"]
    assert cross["relative_gap"] <= 5e-3
    assert cross["relative_gap"] == pytest.approx(
        abs(cross["indirect_objective"] - cross["collocation_objective"])
        / cross["collocation_objective"]
    )
    assert cross["collocation_objective"] == pytest.approx(plan["energy"]["objective"])


def test_a_plan_in_a_current_through_the_container(base_url: str) -> None:
    """examples/current.json: case 1 in a following current costs less than in still water,
    both methods agree, and the indirect method runs on the image's library for a uniform
    current (its numbers are inputs of the shooting functions)."""
    plans = {}
    for name in ("case1", "current"):
        resp = httpx.post(f"{base_url}/plan", json=example(name), timeout=120)
        assert resp.status_code == 200, resp.text
        plans[name] = resp.json()
        assert plans[name]["status"] == "optimal", plans[name]["message"]
        assert plans[name]["cross_check"]["relative_gap"] <= 5e-3
    flowing = plans["current"]
    assert flowing["solver"]["current"] == {"x": "0.2", "y": "0.2", "uniform": True, "steady": True}
    assert flowing["solver"]["indirect"]["codegen"] is True
    assert flowing["energy"]["objective"] < 0.7 * plans["case1"]["energy"]["objective"]


def test_the_harbour_and_a_replanning_stream_through_the_container(base_url: str) -> None:
    """examples/harbour.json (a frame, zones, the region, a vessel) answers optimal from the
    image (pyproj and shapely in it) and exports as a WPL mission, and a WS /replan session
    starts and steps."""
    from websockets.sync.client import connect

    resp = httpx.post(f"{base_url}/plan", json=example("harbour"), timeout=240)
    assert resp.status_code == 200, resp.text[:300]
    body = resp.json()
    assert body["status"] == "optimal", body["message"]
    assert body["trajectory"]["lat"] is not None
    assert {c["name"] for c in body["clearance"]} >= {"breakwater", "pier", "island", "region"}
    # exported for an autopilot from the image (the harbour remembered: planned again fast)
    wpl = httpx.post(f"{base_url}/export/mavlink-wpl", json=example("harbour"), timeout=240)
    assert wpl.status_code == 200 and wpl.text.startswith("QGC WPL 110\n"), wpl.text[:300]
    request = example("case1")
    request["method"] = "collocation"
    with connect(base_url.replace("http", "ws", 1) + "/replan", open_timeout=30) as ws:
        ws.send(json.dumps({"type": "start", "request": request, "deadline": 5.0}))
        first = json.loads(ws.recv(timeout=120))
        assert first["type"] == "plan" and first["seq"] == 0, first
        assert first["status"] == "optimal", first
        tr = first["trajectory"]
        state = {k: float(np.interp(1.0, tr["t"], tr[k])) for k in ("x", "y", "psi", "u", "v", "r")}
        ws.send(json.dumps({"type": "update", "t": 1.0, "state": state}))
        step = json.loads(ws.recv(timeout=60))
        assert (
            step["type"] == "plan" and step["seq"] == 1 and step["status"] in ("optimal", "kept")
        ), step
        ws.send(json.dumps({"type": "close"}))


def test_the_api_killed_with_a_job_acknowledged_finishes_it_after_a_restart(
    base_url: str,
) -> None:
    cid = container("auvplan")
    body = example("case1")
    body["options"] = {**body["options"], "nodes": 400, "samples": 51}
    resp = httpx.post(f"{base_url}/jobs", json=body, timeout=30)
    assert resp.status_code == 202, resp.text
    job_id = resp.json()["id"]
    engine("kill", "--signal", "KILL", cid)
    assert engine("inspect", "--format", "{{.State.Running}}", cid).strip() == "false"
    with pytest.raises(httpx.HTTPError):
        httpx.get(base_url + "/health", timeout=3)
    engine("start", cid)  # the same container: the same data volume
    wait_healthy(base_url)
    job = wait_done(base_url, job_id)
    assert job["status"] == "done", job
    assert job["result"]["status"] in ("optimal", "acceptable"), job["result"]["status"]
    assert container("auvplan") == cid


def test_sessions_through_the_proxy_land_on_both_replicas() -> None:
    """WS /replan through nginx (docker-compose.yml's proxy; after the API container above was
    killed and started again, perhaps at another address): sessions opened on one port land on
    both API replicas (at random: up to 12 sessions until both are seen), each answered by the
    replica it opened on, and a step of each comes back on its own connection."""
    from websockets.sync.client import connect

    proxy = os.environ.get("AUVPLAN_PROXY_URL")
    if not proxy:
        pytest.skip("no proxy (AUVPLAN_PROXY_URL)")
    request = example("case1")
    request["method"] = "collocation"
    request["options"] = {**request.get("options", {}), "nodes": 40}
    servers: list[str] = []
    for _ in range(12):
        with connect(proxy.replace("http", "ws", 1) + "/replan", open_timeout=30) as ws:
            ws.send(json.dumps({"type": "start", "request": request, "deadline": 5.0}))
            first = json.loads(ws.recv(timeout=180))
            assert first["type"] == "plan" and first["status"] == "optimal", first
            tr = first["trajectory"]
            names = ("x", "y", "psi", "u", "v", "r")
            state = {k: float(np.interp(1.0, tr["t"], tr[k])) for k in names}
            ws.send(json.dumps({"type": "update", "t": 1.0, "state": state}))
            step = json.loads(ws.recv(timeout=60))
            assert step["type"] == "plan" and step["seq"] == 1, step
            servers.append(first["server"])
            ws.send(json.dumps({"type": "close"}))
        if len(set(servers)) == 2:
            break
    assert len(set(servers)) == 2, servers
