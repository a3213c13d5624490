"""A client generated with openapi-python-client from the running service's OpenAPI document
(no generator warning), used as a mission tool would: /plan, /jobs (polled to done, the result
typed as the plan response), /jobs/{id}/plot and /plot (bytes of a PNG).

The generator lives in a venv of its own (.venv-client, made by `make pytest` from
tests/tools/openapi-client-requirements.txt: it needs an older httpx than the project's), and so
does the generated client, which runs there in a subprocess."""

from __future__ import annotations

import json
import os
import subprocess
import time
from pathlib import Path

import httpx
import pytest

from tests.servers import ROOT

VENV = Path(os.environ.get("AUVPLAN_CLIENT_VENV", ROOT / ".venv-client"))
GENERATOR = VENV / "bin" / "openapi-python-client"
# The generator knows no image/* types; its documented override reads them as bytes.
CONFIG = """content_type_overrides:
  image/png: application/octet-stream
  image/svg+xml: application/octet-stream
"""

USE = r"""
import json, sys, time
from auvplan_client import Client
from auvplan_client.api.plan import plan_plan_post
from auvplan_client.api.jobs import submit_job_jobs_post, get_job_jobs_job_id_get
from auvplan_client.api.jobs import plot_job_jobs_job_id_plot_get
from auvplan_client.api.pictures import plot_plot_post
from auvplan_client.models import JobCreated, JobOut, PlanRequest, PlanResponse
from auvplan_client.types import File

base_url, body = sys.argv[1], json.loads(sys.argv[2])
out = {}
with Client(base_url=base_url, timeout=120) as client:
    request = PlanRequest.from_dict(body)
    plan = plan_plan_post.sync(client=client, body=request)
    assert isinstance(plan, PlanResponse), plan
    out["plan_status"] = str(plan.status)
    out["plan_energy"] = plan.energy.objective
    created = submit_job_jobs_post.sync(client=client, body=request)
    assert isinstance(created, JobCreated), created
    deadline = time.monotonic() + 120
    while True:
        job = get_job_jobs_job_id_get.sync(job_id=created.id, client=client)
        assert isinstance(job, JobOut), job
        if str(job.status) in ("done", "failed", "cancelled"):
            break
        assert time.monotonic() < deadline, job.status
        time.sleep(0.2)
    out["job_status"] = str(job.status)
    out["job_result_type"] = type(job.result).__name__
    out["job_energy"] = job.result.energy.objective
    picture = plot_job_jobs_job_id_plot_get.sync(job_id=created.id, client=client)
    assert isinstance(picture, File), picture
    out["job_plot"] = picture.payload.read(8).hex()
    picture = plot_plot_post.sync(client=client, body=request)
    assert isinstance(picture, File), picture
    out["plot"] = picture.payload.read(8).hex()
print(json.dumps(out))
"""

PNG = b"\x89PNG\r\n\x1a\n".hex()


@pytest.mark.skipif(
    not GENERATOR.exists() and not os.environ.get("CI"),
    reason="needs the generator's venv (make pytest makes .venv-client)",
)
def test_a_generated_client_plans_runs_a_job_and_draws(base_url: str, tmp_path: Path) -> None:
    document = httpx.get(base_url + "/openapi.json", timeout=30)
    assert document.status_code == 200
    (tmp_path / "openapi.json").write_bytes(document.content)
    (tmp_path / "config.yaml").write_text(CONFIG)
    env = {**os.environ, "PATH": f"{VENV / 'bin'}:{os.environ.get('PATH', '')}"}
    args = ["--path", "openapi.json", "--config", "config.yaml", "--meta", "none"]
    gen = subprocess.run(
        [str(GENERATOR), "generate", *args, "--output-path", "auvplan_client"],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    said = gen.stdout + gen.stderr
    assert gen.returncode == 0, said
    assert "warning" not in said.lower(), said
    body = json.loads((ROOT / "examples" / "case1.json").read_text())
    body["method"] = "collocation"
    body["options"] = {**body.get("options", {}), "nodes": 30, "samples": 51}
    use = subprocess.run(
        [str(VENV / "bin" / "python"), "-c", USE, base_url, json.dumps(body)],
        cwd=tmp_path,
        env={**env, "PYTHONPATH": str(tmp_path)},
        capture_output=True,
        text=True,
        timeout=400,
        check=False,
    )
    assert use.returncode == 0, use.stdout + use.stderr
    out = json.loads(use.stdout.strip().splitlines()[-1])
    assert out["plan_status"] == "optimal" and out["job_status"] == "done", out
    assert out["job_result_type"] == "PlanResponse", out
    assert out["job_energy"] == pytest.approx(out["plan_energy"], rel=1e-3)
    assert out["job_plot"] == PNG and out["plot"] == PNG, out


def test_every_documented_example_answers_2xx(base_url: str) -> None:
    """What the docs page's "Try it out" sends by default is each operation's example."""
    document = httpx.get(base_url + "/openapi.json", timeout=30).json()
    tried = []
    pending: list[str] = []
    for path, operations in document["paths"].items():
        for method, op in operations.items():
            body = op.get("requestBody", {}).get("content", {}).get("application/json", {})
            if "example" not in body:
                continue
            resp = httpx.request(method, base_url + path, json=body["example"], timeout=300)
            assert resp.status_code in (200, 202), (path, resp.text[:2000])
            if "Location" in op["responses"].get("202", {}).get("headers", {}):
                assert resp.headers["location"].startswith(path + "/"), path
                pending.append(resp.headers["location"])
            if path == "/batch":
                pending.extend(f"/jobs/{job['id']}" for job in resp.json()["jobs"])
            tried.append(path)
    assert sorted(tried) == sorted(
        ["/plan", "/plot", "/jobs", "/batch", "/track", "/obstacles", "/current", "/ics/models"]
    )
    # what was queued ends (and leaves the server idle for the tests after this one)
    deadline = time.monotonic() + 600
    for location in pending:
        while (status := httpx.get(base_url + location, timeout=30).json()["status"]) in (
            "queued",
            "running",
            "training",
        ):
            assert time.monotonic() < deadline, (location, status)
            time.sleep(0.5)
        assert status in ("done", "ready"), (location, status)
