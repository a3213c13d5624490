"""Jobs on a Dask cluster (``AUVPLAN_DASK_SCHEDULER=tcp://host:8786``) instead of the pool.

The workers must be able to import this project (``service.work.fleet.run_request`` is sent by
reference) and should run one thread each (``--nthreads 1``) with one BLAS/OpenMP thread:
a solve is single-threaded and IPOPT's caches are per process. A job that overruns its time
limit, or is cancelled while it runs, has its worker restarted (a Dask task cannot be
stopped in its thread); this needs workers started with a nanny, which is the default.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import uuid
from typing import Any

from service.work.workers import WorkerLost, WorkerTimeout

log = logging.getLogger("service.work.jobs")


class DaskBackend:
    """Runs ``run_plan`` on a ``distributed`` cluster through an asynchronous Client."""

    name = "dask"

    def __init__(self, client: Any) -> None:
        self.client = client

    @classmethod
    async def connect(cls, address: str, timeout: float = 30) -> DaskBackend:
        from distributed import Client

        client = await Client(address, asynchronous=True, timeout=timeout)
        return cls(client)

    @property
    def slots(self) -> int:
        """One job per worker thread of the cluster as it is now (at least one)."""
        workers = self.client.scheduler_info().get("workers", {})
        return max(1, sum(int(w.get("nthreads", 1)) for w in workers.values()))

    def has_room(self) -> bool:
        return True  # the scheduler queues; the runner keeps at most `slots` jobs there

    async def run(self, payload: dict[str, Any], limit: float, job_id: str) -> dict[str, Any]:
        """As the local backend, without progress (the workers may not see the store)."""
        from distributed import KilledWorker

        from service.work.fleet import run_request

        key = f"auvplan-job-{uuid.uuid4().hex}"
        future = self.client.submit(run_request, payload, key=key, pure=False, retries=0)
        try:
            result: dict[str, Any] = await asyncio.wait_for(future.result(), limit)
            return result
        except TimeoutError:
            await self._stop(key, future)
            raise WorkerTimeout(limit) from None
        except asyncio.CancelledError:
            await self._stop(key, future)
            raise
        except KilledWorker as exc:
            raise WorkerLost(deliberate=False) from exc

    async def _stop(self, key: str, future: Any) -> None:
        """Withdraw a task; restart the worker running it, if one is."""
        try:
            processing = await self.client.processing()
            busy = [addr for addr, keys in processing.items() if key in keys]
            await self.client.cancel(future, force=True)
            if busy:
                await self.client.restart_workers(busy, timeout=60)
        except Exception:
            log.exception("could not stop Dask task %s", key)

    async def close(self) -> None:
        with contextlib.suppress(Exception):
            await self.client.close()
