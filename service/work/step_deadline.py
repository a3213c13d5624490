"""A replanning step against its deadline, for a single vehicle's session and a fleet's alike:
the step sent to a worker with what is left of the deadline, tried once more when the worker
was lost, and, past the deadline, its result handed on when it ends (the session takes its
plan on when it is verified).

The figures a session answers by: :data:`SEND_MARGIN` (s of a deadline kept for building and
sending the answer), :data:`WORKER_SHARE` (the share of the time left that a worker's budget
gets), :data:`KEPT_SHARE` (the share of what is left that the proof of the previous plan's
remainder may take) and :data:`LATE_BUDGET` (s a step may go on in its worker past its
answer).
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable
from typing import Any, TypeVar

from service.errors import ServiceBusy
from service.work.workers import Overdue, WorkerPool

SEND_MARGIN = 0.015
WORKER_SHARE = 0.85
KEPT_SHARE = 0.7
LATE_BUDGET = 2.0

A = TypeVar("A")


def worker_seconds(left: float, max_wall_time: float) -> float:
    """A step's budget in its worker (s) when ``left`` s of its deadline are left: its share
    of them, or up to :data:`LATE_BUDGET` (at most the request's ``max_wall_time``) so that
    a step that ends late still ends with a plan the session can take on."""
    return max(WORKER_SHARE * left, min(LATE_BUDGET, max_wall_time))


async def solve_within(
    pool: WorkerPool,
    deadline_at: float,
    fn: Callable[[Any], A],
    make_task: Callable[[float], Any],
    on_late: Callable[[asyncio.Future[Any]], None],
) -> tuple[A | None, str]:
    """``fn(make_task(left))`` in a worker, ``left`` the seconds to ``deadline_at``
    (monotonic) less the send margin; tried once more when the pool was full or a worker
    was lost. (answer, "") or (None, why not); a step still running at the deadline goes
    on, and ``on_late`` gets its future."""
    reason = "no time was left for a solve"
    for _ in range(2):
        left = deadline_at - time.monotonic() - SEND_MARGIN
        if left <= 0.002:
            return None, reason
        try:
            return await pool.run_within(left, fn, make_task(left)), ""
        except Overdue as exc:
            if exc.later is not None:
                exc.later.add_done_callback(on_late)
            why = f"the step did not end in the {left:.3g} s of the deadline left to it"
            return None, why + (" (its plan is used once it ends)" if exc.later else "")
        except ServiceBusy:
            reason = "the solver workers were busy or one was lost"
    return None, reason


def retrieve(future: asyncio.Future[Any]) -> None:
    """Read a side job's outcome nobody waits for (so that asyncio does not log it)."""
    if not future.cancelled():
        future.exception()


def start_kept_proof(
    deadline_at: float, fn: Callable[..., A], warm: Any, problem: Any, t: float, ids: Any
) -> asyncio.Future[A]:
    """``fn(warm, problem, t, time_limit, ids)`` (whether the previous plan's remainder may
    be kept) in a thread of the API process, beside the step, its time limit the
    :data:`KEPT_SHARE` of what is left to ``deadline_at`` (monotonic s)."""
    left = max(0.0, deadline_at - time.monotonic() - SEND_MARGIN)
    loop = asyncio.get_running_loop()
    return loop.run_in_executor(None, fn, warm, problem, t, KEPT_SHARE * left, ids)


async def kept_by(proof: asyncio.Future[A], deadline_at: float) -> A | None:
    """The kept proof's verdict if it ends before ``deadline_at`` (less the send margin);
    None when it does not (it goes on, unread)."""
    try:
        left = max(0.0, deadline_at - time.monotonic() - SEND_MARGIN)
        return await asyncio.wait_for(asyncio.shield(proof), left)
    except TimeoutError:
        proof.add_done_callback(retrieve)
        return None
