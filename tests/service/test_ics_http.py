"""Learned costate models over real HTTP, on a server of their own (its own data directory,
restarted to show that models persist and that an interrupted training is marked failed)."""

from __future__ import annotations

import copy
import json
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from tests.problems import assert_problem, example
from tests.servers import Server

REGION = {"x": [9.5, 10.5], "y": [12.5, 13.5]}


@pytest.fixture
def servers(tmp_path: Path) -> Iterator[list[Server]]:
    made: list[Server] = []
    yield made
    for s in made:
        s.stop()


def _scenario() -> dict[str, Any]:
    body = example("ics")
    return {k: body[k] for k in ("start", "horizon", "obstacles")}


def _plan_body(model: str | None, goal: tuple[float, float], **options: Any) -> dict[str, Any]:
    body = copy.deepcopy(example("ics"))
    body["goal"] = {"x": goal[0], "y": goal[1]}
    body["method"] = "ics"
    body["options"] = {"samples": 51, **({"ics_model": model} if model else {}), **options}
    return body


def _wait_ready(url: str, model_id: str, timeout: float = 150) -> dict[str, Any]:
    deadline = time.monotonic() + timeout
    while True:
        out: dict[str, Any] = httpx.get(f"{url}/ics/models/{model_id}", timeout=10).json()
        if out["status"] != "training":
            return out
        assert time.monotonic() < deadline, "the model is still training"
        time.sleep(0.5)


def test_train_plan_polish_fall_back_and_restart(tmp_path: Path, servers: list[Server]) -> None:
    data = tmp_path / "data"
    server = Server(
        data, tmp_path / "uvicorn.log", AUVPLAN_WORKERS="2", AUVPLAN_QUEUE_SIZE="2"
    ).start()
    servers.append(server)
    url = server.url

    # validation before anything is trained
    bad = {"scenario": _scenario(), "goal_region": {"x": [2, 1], "y": [12, 13]}}
    assert (
        "goal_region.x" in assert_problem(httpx.post(url + "/ics/models", json=bad), 422)["detail"]
    )
    inside = {"scenario": _scenario(), "goal_region": {"x": [5.5, 6.5], "y": [7.5, 8.5]}}
    assert (
        "goal_region" in assert_problem(httpx.post(url + "/ics/models", json=inside), 422)["detail"]
    )
    for model in (None, "0" * 32):
        resp = httpx.post(url + "/plan", json=_plan_body(model, (10, 13)), timeout=30)
        assert "options.ics_model" in assert_problem(resp, 422)["detail"]

    body = {"scenario": _scenario(), "goal_region": REGION, "samples": 9}
    resp = httpx.post(url + "/ics/models", json=body, timeout=30)
    assert resp.status_code == 202, resp.text
    model_id = resp.json()["id"]
    assert resp.json()["status"] == "training"
    assert resp.headers["location"] == f"/ics/models/{model_id}"
    # not ready yet: refused, naming the option
    resp = httpx.post(url + "/plan", json=_plan_body(model_id, (10, 13)), timeout=30)
    assert "training" in assert_problem(resp, 422)["detail"]

    model = _wait_ready(url, model_id)
    assert model["status"] == "ready", model["error"]
    report = model["report"]
    assert report["samples"] == 9 and report["goal_region"] == REGION
    # the training data's solves fanned out over both workers of the pool
    assert report["generation"] == {"executor": "worker pool", "batch": 2}
    assert report["validation"]["terminal_error_max"] < 0.3
    listed = httpx.get(url + "/ics/models", timeout=10).json()["items"]
    assert [m["id"] for m in listed] == [model_id]

    goal = (10.2, 12.8)
    resp = httpx.post(url + "/plan", json=_plan_body(model_id, goal), timeout=60)
    assert resp.status_code == 200, resp.text
    approx = resp.json()
    assert approx["status"] == "approximate" and approx["method"] == "ics"
    assert approx["solver"]["terminal_error"] < 0.3
    ics = approx["solver"]["ics"]
    assert ics["model"] == model_id and ics["used"] is True
    assert ics["prediction_time"] + ics["integration_time"] < 0.5
    assert len(approx["trajectory"]["x"]) == 51

    resp = httpx.post(url + "/plan", json=_plan_body(model_id, goal, polish=True), timeout=120)
    polished = resp.json()
    assert polished["status"] == "optimal", polished["message"]
    assert polished["solver"]["warm_start"] == "ics prediction"
    assert all(c["satisfied"] for c in polished["clearance"])

    # outside the domain: a warning and the regular indirect method, never a silent guess
    resp = httpx.post(url + "/plan", json=_plan_body(model_id, (11.5, 13.0)), timeout=120)
    fallback = resp.json()
    assert fallback["method"] == "indirect" and fallback["status"] == "optimal"
    assert "outside the model's domain" in fallback["warnings"][0]
    assert fallback["solver"]["ics"]["used"] is False

    # a training interrupted by a crash is failed after the restart; the ready model persists
    resp = httpx.post(url + "/ics/models", json={**body, "samples": 400}, timeout=30)
    interrupted = resp.json()["id"]
    server.kill()
    server = Server(
        data, tmp_path / "uvicorn.log", AUVPLAN_WORKERS="2", AUVPLAN_QUEUE_SIZE="2"
    ).start()
    servers.append(server)
    url = server.url
    failed = httpx.get(f"{url}/ics/models/{interrupted}", timeout=10).json()
    assert failed["status"] == "failed" and "stopped" in failed["error"]
    again = httpx.get(f"{url}/ics/models/{model_id}", timeout=10).json()
    assert again["status"] == "ready" and again["report"] == report
    resp = httpx.post(url + "/plan", json=_plan_body(model_id, goal), timeout=60)
    assert resp.json()["solver"]["terminal_error"] == approx["solver"]["terminal_error"]
    assert resp.json()["trajectory"] == approx["trajectory"]

    assert httpx.delete(f"{url}/ics/models/{interrupted}", timeout=10).status_code == 204
    assert_problem(httpx.get(f"{url}/ics/models/{interrupted}", timeout=10), 404)
    assert_problem(httpx.delete(f"{url}/ics/models/{interrupted}", timeout=10), 404)
    assert json.loads((data / "ics" / f"{model_id}.json").read_text())["id"] == model_id
