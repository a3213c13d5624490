"""A fleet's body in the worker process: the distributed scheme one solve after the other,
or on a local pool of processes behind the setting ``fleet_processes``, the same answer."""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor
from typing import Any

import pytest

from schemas.fleet import FleetRequest
from service.config import Settings
from service.inputs.fleet import fleet_job
from service.work import fleet as worker
from tests.service.test_jobs import accepted, own_server, wait

__all__ = ["own_server"]  # the fixture, used here

BODY = {
    "vehicles": [
        {"name": "a", "start": {"x": 0, "y": 0}, "goal": {"x": 10, "y": 10}},
        {"name": "b", "start": {"x": 10, "y": 10}, "goal": {"x": 0, "y": 0}},
    ],
    "separation": 3.0,
    "horizon": 10.0,
    "scheme": "distributed",
    "options": {"nodes": 30, "max_wall_time": 60},
}


def test_the_distributed_scheme_answers_the_same_with_or_without_a_pool(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    pools: list[int] = []
    real = worker.process_pool

    def counted(n: int) -> ProcessPoolExecutor:
        pools.append(n)
        return real(n)

    monkeypatch.setattr(worker, "process_pool", counted)
    energies = []
    for processes in (0, 2):
        settings = Settings(fleet_processes=processes)
        monkeypatch.setattr(worker, "get_settings", lambda s=settings: s)
        job = fleet_job(FleetRequest.model_validate(BODY), settings, None, check=False)
        body = worker.fleet_body(job)
        assert body["status"] == "optimal" and body["scheme"] == "distributed"
        assert body["closest"]["min_distance"] >= 3.0 * (1 - 1e-6)
        energies.append(body["total_energy"])
    assert pools == [2]  # the pool only with the setting
    assert energies[0] == energies[1]


def test_a_fleet_job_on_the_dask_cluster_spreads_its_vehicles_solves_over_it(
    own_server: Any, base_url: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A fleet job (scheme distributed) on a server whose jobs run on a Dask cluster of two
    single-threaded workers: its per-vehicle solves are tasks of their own on the cluster
    (seen in the workers' logs), and its answer is the pool-less server's."""
    distributed = pytest.importorskip("distributed")
    monkeypatch.setenv("OMP_NUM_THREADS", "1")  # the cluster's worker processes inherit it
    with (
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        server = own_server(AUVPLAN_DASK_SCHEDULER=cluster.scheduler_address).start()
        remote = wait(server.url, accepted(server.url, BODY), timeout=180)
        logs = client.run(lambda dask_worker: sorted({str(e[0]) for e in dask_worker.state.log}))
        server.stop()
    local = wait(base_url, accepted(base_url, BODY), timeout=180)
    assert remote["status"] == local["status"] == "done", remote["error"]
    ours, theirs = remote["result"], local["result"]
    assert ours["status"] == "optimal" and ours["scheme"] == "distributed", ours["message"]
    assert ours["total_energy"] == pytest.approx(theirs["total_energy"], rel=1e-9)
    solves = [k for keys in logs.values() for k in keys if k.startswith("solve_vehicle-")]
    assert len(solves) >= 2 * 2  # two vehicles, at least two iterations
