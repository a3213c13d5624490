"""Worker processes that retire themselves past a memory limit, without losing a task.

A solver worker keeps the NLPs and IPOPT solvers it builds in caches bounded by entry count,
not by size, so its resident memory grows with the structures it has seen (node counts,
obstacle counts, schemes). :class:`RecyclingExecutor` is a ProcessPoolExecutor whose worker
processes measure their resident set size (RSS) after each task and, past ``max_rss_mb``,
deliver the task's result and then exit. It is the standard library's ``max_tasks_per_child``
path (the result carries the worker's ``exit_pid``, the executor joins that process and
spawns a replacement), decided by memory instead of a task count: nothing in flight fails,
tasks waiting in the executor's queue go to the other workers or the replacement. (A worker
that simply exited would mark the pool broken and fail every other future.)

Each result comes back wrapped in a :class:`WorkerReport` (the value, the worker's pid, its
RSS in MB after the task, its task count, whether it retires) for the pool to unwrap and
record. A replacement warms up (``warm_up``) before its first task unless a task is already
waiting for it.

This reuses the executor's private worker protocol of CPython 3.11 (``_spawn_process``,
``_process_worker``'s queues and ``_sendback_result``); the project pins Python 3.11 and the
tests exercise the path through real processes.
"""

from __future__ import annotations

import logging
import os
import queue
import resource
import sys
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures import process as _stdlib_process
from dataclasses import dataclass
from typing import Any

log = logging.getLogger("service.work.workers")

_process: Any = _stdlib_process  # its worker protocol is private (untyped here)
_IDLE_WAIT = 0.05  # s a replacement waits for a queued task before it warms up


def rss_mb() -> float:
    """This process's resident set size now, in MB (2**20 bytes): /proc/self/statm on Linux,
    else the peak RSS from getrusage (an upper bound of the current one)."""
    try:
        with open("/proc/self/statm", "rb") as f:
            pages = int(f.read().split()[1])
        return pages * os.sysconf("SC_PAGE_SIZE") / 2**20
    except (OSError, ValueError, IndexError):
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KB on Linux, B on macOS
        return float(peak) / (2**20 if sys.platform == "darwin" else 2**10)


@dataclass(frozen=True)
class WorkerReport:
    """What a worker sends back with a task's value: its pid, its RSS (MB) after the task,
    how many tasks it has run (this one included) and whether it now retires."""

    value: Any
    pid: int
    rss_mb: float
    tasks: int
    retiring: bool


def _over(limit_mb: float, rss: float) -> bool:
    return limit_mb > 0 and rss > limit_mb


_NOTHING: Any = object()  # no call item taken (None is one: the executor's shutdown sentinel)


def _warm_when_idle(call_queue: Any, warm_up: Callable[[], object]) -> Any:
    """Run ``warm_up`` unless a call item (a task, or None: shut down) is already waiting;
    return that item, or _NOTHING. A failed warm-up is logged, never fatal (an initializer
    that fails breaks the pool)."""
    try:
        return call_queue.get(block=True, timeout=_IDLE_WAIT)
    except queue.Empty:
        pass
    try:
        warm_up()
    except Exception:
        log.exception("warm-up of a replacement worker failed")
    return _NOTHING


def _worker(
    call_queue: Any,
    result_queue: Any,
    initializer: Callable[..., object] | None,
    initargs: tuple[Any, ...],
    max_rss_mb: float,
    warm_up: Callable[[], object] | None,
) -> None:
    """The worker process's loop: CPython 3.11's ``_process_worker`` with the exit decided by
    RSS after each task (``max_rss_mb`` > 0) and each value wrapped in a WorkerReport."""
    if initializer is not None:
        try:
            initializer(*initargs)
        except BaseException:
            log.critical("Exception in initializer:", exc_info=True)
            return  # the parent sees the process stop and marks the pool broken
    pending = _warm_when_idle(call_queue, warm_up) if warm_up is not None else _NOTHING
    pid = os.getpid()
    tasks = 0
    while True:
        call_item = pending if pending is not _NOTHING else call_queue.get(block=True)
        pending = _NOTHING
        if call_item is None:  # shutdown: wake the executor's manager thread
            result_queue.put(pid)
            return
        tasks += 1
        try:
            value = call_item.fn(*call_item.args, **call_item.kwargs)
        except BaseException as e:
            exc = _process._ExceptionWithTraceback(e, e.__traceback__)
            retiring = _over(max_rss_mb, rss_mb())
            _process._sendback_result(
                result_queue, call_item.work_id, exception=exc, exit_pid=pid if retiring else None
            )
        else:
            rss = rss_mb()
            retiring = _over(max_rss_mb, rss)
            report = WorkerReport(value, pid, rss, tasks, retiring)
            del value
            _process._sendback_result(
                result_queue, call_item.work_id, result=report, exit_pid=pid if retiring else None
            )
            del report
        del call_item
        if retiring:
            return


class RecyclingExecutor(ProcessPoolExecutor):
    """A ProcessPoolExecutor (spawn) whose workers retire past ``max_rss_mb`` (0: never) after
    delivering their task's result; the executor keeps ``max_workers`` processes, replacing
    each that retires (``recycled`` counts them). Replacements run ``warm_up`` first when
    idle. Every future's value is a :class:`WorkerReport`."""

    def __init__(
        self,
        max_workers: int,
        mp_context: Any,
        initializer: Callable[..., object] | None = None,
        initargs: tuple[Any, ...] = (),
        max_rss_mb: float = 0,
        warm_up: Callable[[], object] | None = None,
    ) -> None:
        if mp_context.get_start_method() == "fork":
            raise ValueError("a recycling executor needs the spawn or forkserver start method")
        super().__init__(max_workers, mp_context, initializer, initargs)
        self.max_rss_mb = max_rss_mb
        self.recycled = 0
        self._warm_up = warm_up
        self._spawned = 0

    def _adjust_process_count(self) -> None:
        # Called on submit and, by the manager thread, after a worker retired. Keep the pool
        # full: the stock rule (spawn only when no worker is idle by the idle-worker count)
        # can leave fewer processes than max_workers after retirements (CPython gh-115634).
        me: Any = self  # the executor's private state (untyped)
        me._idle_worker_semaphore.acquire(blocking=False)  # keep its count bounded
        while len(me._processes) < me._max_workers:
            self._spawn_process()

    def _spawn_process(self) -> None:
        me: Any = self
        replacement = self._spawned >= me._max_workers
        # Started from the manager thread when it replaces a worker: the worker's death signal
        # (service.work.workers._die_with) then follows that thread, which lives as long as the
        # executor.
        p = me._mp_context.Process(
            target=_worker,
            args=(
                me._call_queue,
                me._result_queue,
                me._initializer,
                me._initargs,
                self.max_rss_mb,
                self._warm_up if replacement else None,
            ),
        )
        p.start()
        me._processes[p.pid] = p
        self._spawned += 1
        if replacement:
            self.recycled += 1
