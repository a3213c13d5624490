"""What a worker runs for a fleet's POST /plan: a fleet job -> its schemes -> the
fleet's response body (the fields of :class:`schemas.fleet.FleetResponse`).

Each vehicle's answer is a /plan response body made by the single plan's own
:func:`service.work.planning.answer_of` (its trajectory, controls, energy, certificate with the
vehicles before it among its obstacles, re-simulation, tracking); the fleet adds every pair's
proof, the closest pair and when, the total energy, the order and the scheme.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable, Iterable
from typing import Any

from schemas.fleet import FleetRequest
from service.config import get_settings
from service.inputs.fleet import FleetJob, fleet_job
from service.outputs.exports import ExportOptions
from service.outputs.exports.fleet import export_fleet
from service.outputs.responses import Body, json_safe, to_json
from service.work.planning import answer_of, run_plan
from solvers.budget import Budget
from solvers.fleet import FleetOutcome, plan_fleet
from solvers.fleet.distributed import process_pool
from solvers.fleet.schemes import runs_distributed

__all__ = [
    "answer_fleet",
    "cluster_map",
    "fleet_body",
    "fleet_body_of",
    "on_dask_worker",
    "plan_fleet_job",
    "run_fleet_export",
    "run_request",
]


def run_fleet_export(
    payload: dict[str, Any], fmt: str, options: ExportOptions, vehicle: str | None
) -> bytes:
    """Plan a fleet's /plan body (admitted before), then export it as ``fmt``: one vehicle's
    file, or the fleet's GeoJSON collection (:func:`export_fleet`)."""
    answer = run_request(payload)
    return export_fleet(payload, answer, fmt, options, vehicle)


def run_request(
    payload: dict[str, Any],
    progress: Any = None,
    received_at: float | None = None,
    budget: Budget | None = None,
) -> dict[str, Any]:
    """A stored /plan body (a job's) planned and answered: a fleet's when it has
    ``vehicles`` (translated without the proofs made at its admission), else a single plan's
    (:func:`service.work.planning.run_plan`)."""
    if "vehicles" not in payload:
        return run_plan(payload, progress, received_at, budget)
    job = fleet_job(FleetRequest.model_validate(payload), get_settings(), None, check=False)
    return fleet_body(job, received_at)


def answer_fleet(job: FleetJob, progress: Any = None, received_at: float | None = None) -> bytes:
    """A fleet's POST /plan in a worker: the answer as JSON bytes."""
    return to_json(fleet_body(job, received_at))


def fleet_body(job: FleetJob, received_at: float | None = None) -> Body:
    """Plan a fleet job within its budget (from ``received_at``, epoch s) and answer."""
    budget = Budget(job.max_wall_time, since=received_at)
    return fleet_body_of(job, plan_fleet_job(job, budget), budget)


def plan_fleet_job(job: FleetJob, budget: Budget) -> FleetOutcome:
    """The fleet job planned by its schemes within ``budget``. The distributed scheme's
    per-vehicle solves run over the Dask cluster when the job runs on one of its workers
    (:func:`cluster_map`); else one after the other in this process, or, with the setting
    ``fleet_processes``, in a pool of that many fresh processes started for it."""
    options = [j.method for j in job.jobs]
    processes = get_settings().fleet_processes
    distributed = runs_distributed(job.scheme, job.fleet.size)
    if distributed and on_dask_worker():
        return plan_fleet(job.fleet, options, budget, job.scheme, job.sweeps, cluster_map)
    # a daemonic worker (a Dask worker's) may not start processes: one after the other there
    if processes and distributed and not multiprocessing.current_process().daemon:
        with process_pool(min(processes, job.fleet.size)) as pool:
            return plan_fleet(job.fleet, options, budget, job.scheme, job.sweeps, pool.map)
    return plan_fleet(job.fleet, options, budget, job.scheme, job.sweeps)


def _status(outcome: FleetOutcome) -> str:
    """``optimal`` when all is proven; else the first vehicle's status that is not, else
    ``not_converged`` (a pair's separation not proven)."""
    if outcome.proven:
        return "optimal"
    return next(
        (o.plan.status for o in outcome.outcomes if o.plan.status != "optimal"), "not_converged"
    )


def fleet_body_of(job: FleetJob, outcome: FleetOutcome, budget: Budget) -> Body:
    """The fleet's response body of the solvers' outcome."""
    names = job.fleet.names
    vehicles = [
        {"name": name, "plan": answer_of(j, o, budget)}
        for name, j, o in zip(names, job.jobs, outcome.outcomes, strict=True)
    ]
    pairs = [p.as_dict() for p in outcome.pairs]
    closest = outcome.closest
    assert closest is not None  # a fleet has two vehicles at least
    failures = outcome.failures(names)
    if failures:
        message = "not proven: " + "; ".join(failures)
    else:
        message = (
            f"every vehicle's plan verified and every pair proven apart in continuous time: "
            f"the closest, {closest.a!r} and {closest.b!r}, {closest.min_distance:.6g} m at "
            f"t = {closest.at_time:.6g} s (separation {closest.required:g} m)"
        )
    return json_safe(
        {
            "status": _status(outcome),
            "message": message,
            "scheme": outcome.scheme,
            "order": [names[i] for i in outcome.order],
            "swaps": outcome.swaps,
            "total_energy": outcome.total_energy,
            "closest": closest.as_dict(),
            "pairs": pairs,
            "vehicles": vehicles,
            "planning_seconds": outcome.seconds,
            "warnings": [],
        }
    )


def on_dask_worker() -> bool:
    """Whether this runs as a task on a Dask worker (a job on the cluster)."""
    try:
        from distributed import get_worker

        get_worker()
    except (ImportError, ValueError):
        return False
    return True


def cluster_map(fn: Callable[[Any], Any], tasks: Iterable[Any]) -> list[Any]:
    """``map`` over the Dask cluster from a task on one of its workers: the task leaves its
    worker thread while the tasks it submits run (``worker_client``), so a cluster of one
    single-threaded worker runs them too."""
    from distributed import worker_client

    with worker_client() as client:
        futures = client.map(fn, list(tasks), pure=False)
        return list(client.gather(futures))
