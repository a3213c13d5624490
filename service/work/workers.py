"""The solver worker pool: solves run in separate processes so the event loop never blocks.

Each worker is a spawned process with one BLAS/OpenMP thread; the NLPs and IPOPT solvers it
builds stay in its own caches, so a worker gets faster as it sees the same structures again.
Admission is bounded: at most ``workers + queue_size`` requests are in flight; the next one is
refused with 503 and Retry-After rather than queued without end.

:meth:`WorkerPool.run_within` waits for a task at most a given time (POST /plan's backstop):
past it the caller gets :class:`Overdue` at once, and the task is withdrawn if no worker has
taken it yet, else left to end in its worker (a plan holds its own budget), unread; its slot
stays taken until then.

:meth:`WorkerPool.run_limited` is the same with a hard time limit and cancellation, for the
job runner: a process pool cannot stop one task, so a task that overruns (or is cancelled
while it runs) costs the pool its processes: they are killed and a fresh set replaces them.
Whatever else was running in them fails with :class:`WorkerLost` (``deliberate`` set), so
that its caller can retry it, or with ServiceBusy in :meth:`WorkerPool.run` (as for a crash).

Memory is bounded per process: with ``max_rss_mb`` set, a worker whose resident memory is past
it after a task delivers that task's result and is replaced (service.work.recycling), without
failing anything in flight; :meth:`WorkerPool.memory` reports each worker's RSS at its last
task, the limit and how many workers were recycled (GET /health).
"""

from __future__ import annotations

import asyncio
import contextlib
import ctypes
import multiprocessing as mp
import os
import signal
import sys
import weakref
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any, TypeVar

from service.errors import ServiceBusy
from service.work.recycling import RecyclingExecutor, WorkerReport

T = TypeVar("T")

_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
_PR_SET_PDEATHSIG = 1


def _init_worker(parent: int | None = None) -> None:
    for var in _THREAD_VARS:
        os.environ[var] = "1"
    if parent is not None:
        _die_with(parent)


def _die_with(parent: int) -> None:
    """Have the kernel kill this worker when the service process dies (Linux), so that a
    crashed (kill -9) service leaves no solver running without an owner. (Strictly: when the
    thread that started it ends; the executor starts its processes in the thread that
    submits, the event loop's, which lives as long as the service.)"""
    if not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):
        return
    if os.getppid() != parent:  # it died before the request: nothing will signal us
        os._exit(1)


def _warm_up() -> str:
    """Import the solver stack and plan a small problem with the default mesh and one obstacle,
    so the first request of that common structure finds its NLPs (full and screening mesh),
    IPOPT solvers, re-simulation and indirect functions built: once from the guesses, once
    again (the warm start of a repeated request) and once with the goal moved (the warm start
    of a replanning step). The warm-up's own scenario is all that stays in the solution memory
    (it is keyed by scenario, so no real plan starts from it)."""
    from service.work.planning import run_plan

    body: dict[str, Any] = {
        "start": {"x": 0, "y": 0},
        "goal": {"x": 1, "y": 1},
        "horizon": 5.0,
        "obstacles": [{"x": "2 + 0.1*t", "y": 0, "clearance": 0.5}],
        "options": {"max_starts": 1, "samples": 3},
    }
    run_plan(body)  # both methods: the indirect functions too
    again = {**body, "method": "collocation"}  # only the warm-start solvers are new below
    run_plan(again)
    run_plan({**again, "goal": {"x": 1.1, "y": 0.9}})
    from service.config import get_settings
    from solvers.indirect.prepare import prebuild

    # the indirect method's functions of the common structures (setting prebuild_obstacles):
    # their compiled libraries from the cache, or their builds started (detached, one per
    # structure across all processes) while the VM serves
    prebuild(get_settings().prebuild_obstacles)
    return "ok"


class WorkerTimeout(Exception):
    """A task ran past its time limit; its worker processes were replaced."""

    def __init__(self, limit: float) -> None:
        super().__init__(f"the task ran longer than its time limit of {limit:g} s")
        self.limit = limit


class Overdue(Exception):
    """A task had not ended within the time its caller would wait (it was not stopped).

    ``later``: when a worker had the task already, a future of its result (as
    :meth:`WorkerPool.run` would return it) for a caller that still wants it once it ends;
    None when the task was withdrawn before it started."""

    def __init__(self, limit: float, later: asyncio.Future[Any] | None = None) -> None:
        super().__init__(f"the task had not ended after {limit:g} s")
        self.limit = limit
        self.later = later


class WorkerLost(Exception):
    """The worker process running a task died. ``deliberate``: it was killed by the pool
    itself (another task's timeout or cancellation, or shutdown), not by the task."""

    def __init__(self, deliberate: bool) -> None:
        why = "was replaced by the pool" if deliberate else "died (crash or out of memory)"
        super().__init__(f"the worker process running the task {why}")
        self.deliberate = deliberate


class WorkerPool:
    """A bounded process pool for solves.

    ``max_rss_mb``: a worker past this resident memory (MB) after a task is replaced (0: no
    limit); ``warm_replacements``: a replacement runs the warm-up before its first task (when
    no task is waiting for it)."""

    def __init__(
        self,
        workers: int,
        queue_size: int,
        retry_after: int,
        max_rss_mb: float = 0,
        warm_replacements: bool = False,
    ) -> None:
        self.workers = workers
        self.capacity = workers + queue_size
        self.retry_after = retry_after
        self.in_flight = 0
        self.max_rss_mb = max_rss_mb
        self._warm_replacements = warm_replacements
        self._reports: dict[int, WorkerReport] = {}  # the last report of each worker (by pid)
        self._last_recycled: WorkerReport | None = None
        self._recycled_before = 0  # by the executors since replaced
        self._executor: RecyclingExecutor = self._new_executor()
        # executors this pool killed on purpose (their tasks' failures are not the tasks' own)
        self._killed: weakref.WeakSet[ProcessPoolExecutor] = weakref.WeakSet()

    def _new_executor(self) -> RecyclingExecutor:
        for var in _THREAD_VARS:  # inherited by spawned children before their imports
            os.environ.setdefault(var, "1")
        return RecyclingExecutor(
            max_workers=self.workers,
            mp_context=mp.get_context("spawn"),
            initializer=_init_worker,
            initargs=(os.getpid(),),
            max_rss_mb=self.max_rss_mb,
            warm_up=_warm_up if self._warm_replacements else None,
        )

    def _unwrap(self, report: Any) -> Any:
        """Record a worker's report (without its value) and return the value."""
        if not isinstance(report, WorkerReport):
            raise TypeError(f"a worker answered {type(report).__name__}, not a WorkerReport")
        record = WorkerReport(None, report.pid, report.rss_mb, report.tasks, report.retiring)
        if report.retiring:
            self._reports.pop(report.pid, None)
            self._last_recycled = record
        else:
            self._reports[report.pid] = record
        return report.value

    def memory(self) -> dict[str, Any]:
        """The memory figures of GET /health: the limit (MB, 0: none), how many workers were
        recycled past it, the RSS (MB) of the last one at its last task, and each live worker's
        pid, RSS (MB) after its last task (None before its first) and task count."""
        live = sorted(dict(getattr(self._executor, "_processes", None) or {}))
        for pid in [pid for pid in self._reports if pid not in live]:
            del self._reports[pid]  # gone with a replaced executor
        workers = []
        for pid in live:
            report = self._reports.get(pid)
            workers.append(
                {
                    "pid": pid,
                    "rss_mb": round(report.rss_mb, 1) if report else None,
                    "tasks": report.tasks if report else 0,
                }
            )
        last = self._last_recycled
        return {
            "max_rss_mb": self.max_rss_mb,
            "recycled": self._recycled_before + self._executor.recycled,
            "last_recycled_rss_mb": round(last.rss_mb, 1) if last else None,
            "workers": workers,
        }

    async def warm_up(self) -> None:
        await asyncio.gather(*(self.run(_warm_up) for _ in range(self.workers)))

    async def run(self, fn: Callable[..., T], *args: Any) -> T:
        """Run fn(*args) in a worker; ServiceBusy when the pool and its queue are full."""
        if self.in_flight >= self.capacity:
            raise ServiceBusy(self.retry_after)
        self.in_flight += 1
        executor = self._executor
        try:
            loop = asyncio.get_running_loop()
            return self._unwrap(await loop.run_in_executor(executor, fn, *args))
        except BrokenProcessPool as exc:
            # a worker died (killed, out of memory): start a fresh pool, ask the client to retry
            self._replace(executor)
            raise ServiceBusy(self.retry_after) from exc
        finally:
            self.in_flight -= 1

    async def run_within(self, limit: float, fn: Callable[..., T], *args: Any) -> T:
        """Run fn(*args) in a worker and wait at most ``limit`` seconds for it.

        ServiceBusy when the pool and its queue are full, or when a worker died. Past the
        limit, :class:`Overdue`: the task is withdrawn if it has not been handed to a worker,
        else it runs to its end, unread, and keeps its slot (``in_flight``) until then."""
        if self.in_flight >= self.capacity:
            raise ServiceBusy(self.retry_after)
        executor = self._executor
        try:
            future = executor.submit(fn, *args)
        except BrokenProcessPool as exc:
            self._replace(executor)
            raise ServiceBusy(self.retry_after) from exc
        self.in_flight += 1
        loop = asyncio.get_running_loop()

        def release(_: object) -> None:
            self.in_flight -= 1

        def ended(_: object) -> None:  # in the executor's thread
            with contextlib.suppress(RuntimeError):  # the loop is closed: nothing to count
                loop.call_soon_threadsafe(release, None)

        future.add_done_callback(ended)
        waiting = asyncio.wrap_future(future)
        done, _ = await asyncio.wait({waiting}, timeout=limit)
        if not done:
            if future.cancel():  # only succeeds if no worker has it yet
                waiting.add_done_callback(_discard)
                raise Overdue(limit)
            later: asyncio.Future[Any] = loop.create_future()
            waiting.add_done_callback(lambda w: self._settle(w, later))
            raise Overdue(limit, later)
        try:
            return self._unwrap(waiting.result())
        except BrokenProcessPool as exc:
            self._replace(executor)
            raise ServiceBusy(self.retry_after) from exc

    def _settle(self, waiting: asyncio.Future[Any], later: asyncio.Future[Any]) -> None:
        """Pass an overdue task's outcome to its ``later`` future (unread: retrieved here)."""
        if waiting.cancelled():
            later.cancel()
        elif waiting.exception() is not None:
            later.set_exception(waiting.exception())  # type: ignore[arg-type]
        else:
            try:
                later.set_result(self._unwrap(waiting.result()))
            except Exception as exc:
                later.set_exception(exc)
        later.add_done_callback(_discard)

    async def run_limited(self, limit: float, fn: Callable[..., T], *args: Any) -> T:
        """Run fn(*args) in a worker for at most ``limit`` seconds.

        ServiceBusy when the pool and its queue are full (nothing was started); WorkerTimeout
        past the limit and WorkerLost when the worker died, both after the workers were
        replaced. Cancelling the caller stops the task: it is withdrawn if it has not
        started, else its workers are replaced."""
        if self.in_flight >= self.capacity:
            raise ServiceBusy(self.retry_after)
        self.in_flight += 1
        executor = self._executor
        try:
            try:
                future = executor.submit(fn, *args)
            except BrokenProcessPool as exc:
                deliberate = executor in self._killed
                self._replace(executor)
                raise WorkerLost(deliberate) from exc
            try:
                return self._unwrap(await asyncio.wait_for(asyncio.wrap_future(future), limit))
            except TimeoutError:
                if not future.cancel():
                    self._replace(executor)
                raise WorkerTimeout(limit) from None
            except asyncio.CancelledError:
                if not future.cancel():
                    self._replace(executor)
                raise
            except BrokenProcessPool as exc:
                deliberate = executor in self._killed
                self._replace(executor)
                raise WorkerLost(deliberate) from exc
        finally:
            self.in_flight -= 1

    def _replace(self, executor: RecyclingExecutor) -> None:
        """Kill ``executor``'s processes and, if it is the current one, start a fresh set.
        Idempotent: replacing an executor already replaced only makes sure it is dead."""
        if executor is self._executor:
            self._recycled_before += executor.recycled
            self._reports.clear()  # its workers are gone
            self._executor = self._new_executor()
        self._killed.add(executor)
        _kill(executor)

    def shutdown(self) -> None:
        self._executor.shutdown(wait=True, cancel_futures=True)


def _discard(future: asyncio.Future[Any]) -> None:
    """Retrieve an unread task's outcome (so that asyncio does not log it as lost)."""
    if not future.cancelled():
        future.exception()


def _kill(executor: ProcessPoolExecutor) -> None:
    """Stop an executor now, its running tasks too; its manager thread reaps the processes
    (``_processes`` is private but stable: the executor offers no way to stop a task)."""
    processes = list((getattr(executor, "_processes", None) or {}).values())
    for process in processes:
        if process.is_alive():
            process.kill()
    executor.shutdown(wait=False, cancel_futures=True)
