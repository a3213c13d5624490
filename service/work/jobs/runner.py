"""The job runner: asyncio tasks in the service that take queued jobs from the store and run
them on a backend (the local WorkerPool, or a Dask cluster), each under a hard time limit.

* One dispatcher task claims the oldest queued job whenever a backend slot is free (woken by
  a submit or a finished job, and polling every ``poll`` s for jobs queued by others); each
  claimed job runs in its own task.
* Outcomes: the plan's dict -> ``done``; the time limit -> ``failed`` (its worker is stopped and
  replaced); a worker that died under the job -> queued again, ``failed`` after
  ``max_attempts`` runs; a job whose worker the pool replaced because of *another* job -> queued
  again without counting; input the planner refuses -> ``failed`` with the 422 problem.
* The time limit runs from the hand-over to the pool, so it includes a fresh worker's
  start-up (a second or two after a replacement) and any wait behind POST /plan requests.
* Cancelling a running job stops its worker (the pool replaces it: its other tasks are retried
  or get 503, see ``service.work.workers``); a result that still arrives is discarded, because the
  store only records results of jobs that are ``running``.
* :meth:`JobRunner.stop`: no new submits or claims, running jobs get ``grace`` seconds to
  finish, the rest are stopped and queued again (they run after the next start).
* Leases (``service.work.jobs.records``): the runner claims as ``holder`` (its own id) for
  ``lease`` s and renews its running jobs' leases every third of that. A job it no longer holds
  (cancelled through another replica, or expired and taken elsewhere) is stopped here. Every
  renewal also returns the jobs whose lease has passed, anywhere, to the queue.
* The store down (StoreUnavailable): claims pause; an outcome is recorded once it is back
  (retried every ``retry_after`` s), unless its lease has passed meanwhile: then the job runs
  again elsewhere and this outcome is not recorded, so a job never ends twice.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import logging
import os
import socket
import uuid
from collections.abc import Callable
from typing import Any, Protocol

from service.errors import ServiceBusy
from service.work.jobs.progress import run_plan_job
from service.work.jobs.records import LEASE, Job, Store, StoreUnavailable
from service.work.workers import WorkerLost, WorkerPool, WorkerTimeout
from solvers.model.problem import ProblemError

log = logging.getLogger("service.work.jobs")

MAX_ATTEMPTS = 3


class Backend(Protocol):
    """Where jobs run."""

    name: str

    @property
    def slots(self) -> int:
        """How many jobs may run at once."""
        ...

    def has_room(self) -> bool:
        """Whether a job started now would be admitted."""
        ...

    async def run(self, payload: dict[str, Any], limit: float, job_id: str) -> dict[str, Any]:
        """``run_plan(payload)`` for job ``job_id`` within ``limit`` s. Raises ServiceBusy
        (not started), WorkerTimeout, WorkerLost, ProblemError or the planner's own
        exception."""
        ...

    async def close(self) -> None: ...


class LocalBackend:
    """The service's own WorkerPool (shared with POST /plan)."""

    name = "local"

    def __init__(self, pool: WorkerPool, progress_target: str) -> None:
        self.pool = pool
        self.progress_target = progress_target  # the store's file or URL

    @property
    def slots(self) -> int:
        return self.pool.workers

    def has_room(self) -> bool:
        return self.pool.in_flight < self.pool.capacity

    async def run(self, payload: dict[str, Any], limit: float, job_id: str) -> dict[str, Any]:
        # the worker reports the planner's progress into the job's row itself
        return await self.pool.run_limited(
            limit, run_plan_job, payload, self.progress_target, job_id
        )

    async def close(self) -> None:
        return None  # the pool belongs to the app


def problem(status: int, title: str, type_: str, detail: str) -> dict[str, Any]:
    return {"type": type_, "title": title, "status": status, "detail": detail}


class JobRunner:
    """Runs the store's queued jobs on a backend; see the module docstring."""

    def __init__(
        self,
        store: Store,
        backend: Backend,
        time_limit: float,
        *,
        retry_after: int = 2,
        poll: float = 1.0,
        max_attempts: int = MAX_ATTEMPTS,
        lease: float = LEASE,
    ) -> None:
        self.store = store
        self.backend = backend
        self.time_limit = time_limit
        self.retry_after = retry_after
        self.poll = poll
        self.max_attempts = max_attempts
        self.lease = lease
        self.holder = f"{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex[:8]}"
        self.accepting = False
        self._wake = asyncio.Event()
        self._tasks: dict[str, asyncio.Task[None]] = {}
        self._cancelled: set[str] = set()
        self._dispatcher: asyncio.Task[None] | None = None
        self._keeper: asyncio.Task[None] | None = None
        self._backoff = 0.0

    @property
    def running(self) -> int:
        return len(self._tasks)

    async def start(self) -> None:
        requeued, failed = await asyncio.to_thread(self.store.recover, self.max_attempts)
        if requeued or failed:
            log.warning(
                "job store: %d interrupted job(s) queued again, %d failed", requeued, failed
            )
        self.accepting = True
        self._dispatcher = asyncio.create_task(self._dispatch(), name="job-dispatcher")
        self._keeper = asyncio.create_task(self._keep_leases(), name="job-leases")

    def notify(self) -> None:
        """A job was queued: look now rather than at the next poll."""
        self._wake.set()

    async def _dispatch(self) -> None:
        while True:
            self._wake.clear()
            if self._backoff:
                await asyncio.sleep(self._backoff)
                self._backoff = 0.0
            try:
                while len(self._tasks) < self.backend.slots and self.backend.has_room():
                    job = await asyncio.to_thread(
                        self.store.claim, self.time_limit, self.holder, self.lease
                    )
                    if job is None:
                        break
                    task = asyncio.create_task(self._execute(job), name=f"job-{job.id}")
                    self._tasks[job.id] = task
                    task.add_done_callback(functools.partial(self._done, job.id))
            except StoreUnavailable as exc:  # the database is down: try again shortly
                log.warning("job dispatcher: %s", exc)
                self._backoff = float(self.retry_after)
            except Exception:  # the store failed (disk full...): keep the runner alive
                log.exception("job dispatcher")
                self._backoff = float(self.retry_after)
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._wake.wait(), self.poll)

    def _done(self, job_id: str, _: object = None) -> None:
        self._tasks.pop(job_id, None)
        self._cancelled.discard(job_id)
        self._wake.set()

    async def _keep_leases(self) -> None:
        """Every third of the lease: renew ours, stop what we lost, return the expired."""
        while True:
            await asyncio.sleep(self.lease / 3)
            try:
                await self._renew_once()
            except StoreUnavailable as exc:
                log.warning("job leases: %s", exc)
            except Exception:
                log.exception("job leases")

    async def _renew_once(self) -> None:
        ours = list(self._tasks)
        held = await asyncio.to_thread(self.store.renew, self.holder, ours, self.lease)
        for job_id in ours:
            if job_id not in held and job_id in self._tasks:
                log.info("job %s: no longer ours (cancelled, or its lease passed)", job_id)
                await self.abort(job_id)
        requeued, failed = await asyncio.to_thread(self.store.expire, self.max_attempts)
        if requeued or failed:
            log.warning("job leases: %d expired job(s) queued again, %d failed", requeued, failed)
            self._wake.set()

    async def _record(self, what: Callable[..., bool], *args: Any) -> bool:
        """A store write of this runner's outcome, retried while the store is down for up to
        a lease (past it the job is no longer ours: it runs again elsewhere); False if not
        recorded."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + self.lease
        while True:
            try:
                return await asyncio.to_thread(what, *args, self.holder)
            except StoreUnavailable as exc:
                if loop.time() >= deadline:
                    log.error("job %s: outcome not recorded, the store is down: %s", args[0], exc)
                    return False
                log.warning("job outcome waits for the store: %s", exc)
                await asyncio.sleep(self.retry_after)

    async def _execute(self, job: Job) -> None:
        limit = self.time_limit
        if job.id in self._cancelled:  # cancelled between its claim and this task's start
            return
        try:
            result = await self.backend.run(job.request, limit, job.id)
        except asyncio.CancelledError:
            if job.id not in self._cancelled:  # shutdown: run it again after the next start
                await self._record(self.store.requeue, job.id, False)
            return
        except ServiceBusy:  # POST /plan took the pool: not started, try again shortly
            await self._record(self.store.requeue, job.id, False)
            self._backoff = float(self.retry_after)
            return
        except WorkerTimeout:
            await self._fail(
                job,
                problem(
                    504,
                    "Job time limit exceeded",
                    "/problems/job-timeout",
                    f"the job ran longer than its time limit of {limit:g} s "
                    "(AUVPLAN_JOB_TIME_LIMIT); its worker was stopped and replaced",
                ),
            )
            return
        except WorkerLost as exc:
            if exc.deliberate:
                await self._record(self.store.requeue, job.id, False)
            elif job.attempts >= self.max_attempts:
                await self._fail(
                    job,
                    problem(
                        500,
                        "Job failed",
                        "/problems/worker-lost",
                        f"the worker process died while running this job {job.attempts} "
                        "times (crash or out of memory); it is not retried again",
                    ),
                )
            else:
                await self._record(self.store.requeue, job.id, True)
            return
        except ProblemError as exc:
            loc = ".".join(str(p) for p in exc.loc) or "body"
            await self._fail(
                job,
                problem(422, "Unprocessable request", "/problems/unplannable", f"{loc}: {exc}"),
            )
            return
        except Exception as exc:
            log.exception("job %s", job.id)
            await self._fail(
                job,
                problem(500, "Job failed", "/problems/job-error", f"{type(exc).__name__}: {exc}"),
            )
            return
        if not await self._record(self.store.finish, job.id, result):
            log.info("job %s: result discarded (cancelled meanwhile)", job.id)

    async def _fail(self, job: Job, error: dict[str, Any]) -> None:
        await self._record(self.store.fail, job.id, error)

    async def abort(self, job_id: str) -> None:
        """Stop the run of a job that the store already marks cancelled."""
        self._cancelled.add(job_id)
        task = self._tasks.get(job_id)
        if task is not None:
            task.cancel()
            await asyncio.wait([task])

    async def stop(self, grace: float) -> None:
        """Stop admitting and claiming; give running jobs ``grace`` s, then requeue them."""
        self.accepting = False
        for task in (self._dispatcher, self._keeper):
            if task is not None:
                task.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await task
        tasks = dict(self._tasks)
        if tasks:
            log.info("job runner: waiting up to %g s for %d running job(s)", grace, len(tasks))
            pending = set(tasks.values())
            if grace > 0:
                _, pending = await asyncio.wait(pending, timeout=grace)
            for task in pending:
                task.cancel()
            if pending:
                await asyncio.wait(pending)
        for job_id in tasks:  # a task cancelled before it started left its job running
            with contextlib.suppress(StoreUnavailable):  # then its lease returns it
                await asyncio.to_thread(self.store.requeue, job_id, False, self.holder)
        await self.backend.close()
