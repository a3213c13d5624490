"""The solver worker pool: solves run in separate processes so the event loop never blocks.

Each worker is a spawned process with one BLAS/OpenMP thread; the NLPs and IPOPT solvers it
builds stay in its own caches, so a worker gets faster as it sees the same structures again.
Admission is bounded: at most ``workers + queue_size`` requests are in flight; the next one is
refused with 503 and Retry-After rather than queued without end.
"""

from __future__ import annotations

import asyncio
import multiprocessing as mp
import os
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any, TypeVar

from service.errors import ServiceBusy

T = TypeVar("T")

_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def _init_worker() -> None:
    for var in _THREAD_VARS:
        os.environ[var] = "1"


def _warm_up() -> str:
    """Import the solver stack and solve a tiny problem, so the first request is not cold."""
    from service.planning import run_plan

    run_plan(
        {
            "start": {"x": 0, "y": 0},
            "goal": {"x": 1, "y": 1},
            "horizon": 5.0,
            "obstacles": [{"x": "2 + 0.1*t", "y": 0, "clearance": 0.5}],
            "options": {"nodes": 10, "max_starts": 1, "samples": 3},
        }
    )
    return "ok"


class WorkerPool:
    """A bounded process pool for solves."""

    def __init__(self, workers: int, queue_size: int, retry_after: int) -> None:
        self.workers = workers
        self.capacity = workers + queue_size
        self.retry_after = retry_after
        self.in_flight = 0
        self._executor = self._new_executor()

    def _new_executor(self) -> ProcessPoolExecutor:
        for var in _THREAD_VARS:  # inherited by spawned children before their imports
            os.environ.setdefault(var, "1")
        return ProcessPoolExecutor(
            max_workers=self.workers, mp_context=mp.get_context("spawn"), initializer=_init_worker
        )

    async def warm_up(self) -> None:
        await asyncio.gather(*(self.run(_warm_up) for _ in range(self.workers)))

    async def run(self, fn: Callable[..., T], *args: Any) -> T:
        """Run fn(*args) in a worker; ServiceBusy when the pool and its queue are full."""
        if self.in_flight >= self.capacity:
            raise ServiceBusy(self.retry_after)
        self.in_flight += 1
        try:
            loop = asyncio.get_running_loop()
            return await loop.run_in_executor(self._executor, fn, *args)
        except BrokenProcessPool as exc:
            # a worker died (killed, out of memory): start a fresh pool, ask the client to retry
            self._executor.shutdown(wait=False, cancel_futures=True)
            self._executor = self._new_executor()
            raise ServiceBusy(self.retry_after) from exc
        finally:
            self.in_flight -= 1

    def shutdown(self) -> None:
        self._executor.shutdown(wait=True, cancel_futures=True)
