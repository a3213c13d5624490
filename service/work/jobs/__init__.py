"""Asynchronous jobs: POST /jobs queues a /plan request, a runner solves it, GET /jobs/{id}.

Durability: a job is committed to the SQLite store (``<data_dir>/jobs.sqlite3``, WAL,
``synchronous=FULL``) before its 202 is sent, and so is every change of its status. When the
service starts, jobs that the store still marks ``running`` were interrupted (the service died,
or was stopped while they ran): they go back to the queue, at their old place, and run again;
a job found so ``MAX_ATTEMPTS`` times (it may be what kills the service) fails instead, with
that reason. So nothing acknowledged is lost; a job may run more than once, never end twice.

With SQLite, one service process per data directory: start-up takes every ``running`` job as
orphaned. With ``database_url`` set the store is that PostgreSQL database, shared by every
replica: a replica claims queued jobs under a lease it renews, and a job whose lease passes
(its replica died) is queued again and run by another (``service.work.jobs.records``).
With ``dask_scheduler`` set the jobs run on that Dask cluster instead of the local pool.
"""

from __future__ import annotations

import asyncio

from service.config import Settings
from service.work.jobs.records import (
    IdempotencyConflict,
    Job,
    QueueFull,
    Store,
    StoreError,
    StoreUnavailable,
)
from service.work.jobs.runner import MAX_ATTEMPTS, Backend, JobRunner, LocalBackend
from service.work.jobs.store import JobStore
from service.work.workers import WorkerPool

__all__ = [
    "MAX_ATTEMPTS",
    "IdempotencyConflict",
    "Job",
    "JobService",
    "JobStore",
    "QueueFull",
    "Store",
    "StoreError",
    "StoreUnavailable",
    "open_store",
]


def open_store(cfg: Settings) -> Store:
    """The job store the settings name: PostgreSQL at ``database_url``, else the SQLite file
    in ``data_dir``. StoreError (naming the setting) when it cannot be opened."""
    if cfg.database_url:
        from service.work.jobs.pg_store import PgJobStore

        return PgJobStore(cfg.database_url, wait=cfg.database_wait)
    return JobStore(cfg.data_dir)


class JobService:
    """The store, the runner and the settings they need, as the app holds them."""

    def __init__(self, store: Store, runner: JobRunner, max_queued: int, grace: float):
        self.store = store
        self.runner = runner
        self.max_queued = max_queued
        self.grace = grace

    @classmethod
    async def start(cls, cfg: Settings, pool: WorkerPool, store: Store | None = None) -> JobService:
        """The runner started on ``store`` (opened from the settings if not given)."""
        if store is None:
            store = await asyncio.to_thread(open_store, cfg)
        backend: Backend
        if cfg.dask_scheduler:
            from service.work.jobs.dask_backend import DaskBackend

            backend = await DaskBackend.connect(cfg.dask_scheduler)
        else:
            backend = LocalBackend(pool, store.progress_target)
        runner = JobRunner(
            store,
            backend,
            cfg.job_time_limit,
            retry_after=cfg.retry_after,
            lease=cfg.job_lease,
        )
        await runner.start()
        return cls(store, runner, cfg.max_queued_jobs, cfg.job_shutdown_grace)

    async def stop(self) -> None:
        """Graceful: stop admitting, let running jobs finish within the grace, requeue."""
        try:
            await self.runner.stop(self.grace)
        finally:
            self.store.close()
