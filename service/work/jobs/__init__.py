"""Asynchronous jobs: POST /jobs queues a /plan request, a runner solves it, GET /jobs/{id}.

Durability: a job is committed to the SQLite store (``<data_dir>/jobs.sqlite3``, WAL,
``synchronous=FULL``) before its 202 is sent, and so is every change of its status. When the
service starts, jobs that the store still marks ``running`` were interrupted (the service died,
or was stopped while they ran): they go back to the queue, at their old place, and run again;
a job found so ``MAX_ATTEMPTS`` times (it may be what kills the service) fails instead, with
that reason. So nothing acknowledged is lost; a job may run more than once, never end twice.

One service process per data directory: start-up takes every ``running`` job as orphaned.
With ``dask_scheduler`` set the jobs run on that Dask cluster instead of the local pool.
"""

from __future__ import annotations

from service.config import Settings
from service.work.jobs.runner import MAX_ATTEMPTS, Backend, JobRunner, LocalBackend
from service.work.jobs.store import IdempotencyConflict, Job, JobStore, QueueFull
from service.work.workers import WorkerPool

__all__ = [
    "MAX_ATTEMPTS",
    "IdempotencyConflict",
    "Job",
    "JobService",
    "JobStore",
    "QueueFull",
]


class JobService:
    """The store, the runner and the settings they need, as the app holds them."""

    def __init__(self, store: JobStore, runner: JobRunner, max_queued: int, grace: float):
        self.store = store
        self.runner = runner
        self.max_queued = max_queued
        self.grace = grace

    @classmethod
    async def start(cls, cfg: Settings, pool: WorkerPool) -> JobService:
        store = JobStore(cfg.data_dir)
        backend: Backend
        if cfg.dask_scheduler:
            from service.work.jobs.dask_backend import DaskBackend

            backend = await DaskBackend.connect(cfg.dask_scheduler)
        else:
            backend = LocalBackend(pool, str(store.path))
        runner = JobRunner(store, backend, cfg.job_time_limit, retry_after=cfg.retry_after)
        await runner.start()
        return cls(store, runner, cfg.max_queued_jobs, cfg.job_shutdown_grace)

    async def stop(self) -> None:
        """Graceful: stop admitting, let running jobs finish within the grace, requeue."""
        try:
            await self.runner.stop(self.grace)
        finally:
            self.store.close()
