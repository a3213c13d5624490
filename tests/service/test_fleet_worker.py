"""A fleet's body in the worker process: the distributed scheme one solve after the other,
or on a local pool of processes behind the setting ``fleet_processes``, the same answer."""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor

import pytest

from schemas.fleet import FleetRequest
from service.config import Settings
from service.inputs.fleet import fleet_job
from service.work import fleet as worker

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
