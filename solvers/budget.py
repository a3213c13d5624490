"""The wall-clock budget of one plan: every stage asks it how much time is left.

A :class:`Budget` is created from ``options.max_wall_time`` where a request starts (by the
service: when the request arrived, so time spent waiting for a worker counts) and passed down
to every stage: the collocation multi-start, the indirect method, the cross-check, tracking.
A stage that cannot finish in what is left is not started, and says so (:meth:`Budget.cut`);
an IPOPT or Newton run gets at most what is left. A plan whose budget ran out is
``time_limit``, with the best verified plan so far when there is one.

The budget is a soft target: a stage already running finishes its current step (one IPOPT
or Newton iteration, the verification of a candidate), so a plan may end a little after
``seconds``; the service bounds that with a hard backstop at 1.5 x ``seconds`` + 0.3 s.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

from solvers.report import BudgetReport

#: Largest accepted budget (s): the request schema's bound on options.max_wall_time.
MAX_SECONDS = 600.0


class Budget:
    """``seconds`` of wall-clock time from ``since`` (epoch seconds, time.time(); default now).

    ``since`` in the past (a request that waited for a worker) leaves less time. The clock
    is monotonic (``clock``, perf_counter by default) from construction on.
    """

    def __init__(
        self,
        seconds: float,
        since: float | None = None,
        clock: Callable[[], float] = time.perf_counter,
    ) -> None:
        if not (isinstance(seconds, int | float) and math.isfinite(seconds) and seconds > 0):
            raise ValueError(f"max_wall_time: expected a positive finite number, got {seconds!r}")
        self.seconds = float(seconds)
        self._clock = clock
        waited = 0.0 if since is None else max(0.0, time.time() - since)
        self._t0 = clock() - waited
        self.cuts: list[dict[str, Any]] = []

    def elapsed(self) -> float:
        """Seconds since the budget started."""
        return self._clock() - self._t0

    def remaining(self) -> float:
        """Seconds left, never negative."""
        return max(0.0, self.seconds - self.elapsed())

    def expired(self) -> bool:
        return self.elapsed() >= self.seconds

    def allows(self, seconds: float) -> bool:
        """Whether a stage expected to take ``seconds`` fits in what is left."""
        return not self.expired() and seconds <= self.remaining()

    def cut(self, stage: str, **detail: Any) -> None:
        """Record a stage that was skipped or stopped because the time was up."""
        self.cuts.append({"stage": stage, "at": round(self.elapsed(), 4), **detail})

    @property
    def ran_out(self) -> bool:
        """The time is up, or some stage was cut for want of time."""
        return bool(self.cuts) or self.expired()

    def report(self) -> BudgetReport:
        """The budget's figures for the response's solver block (now)."""
        return BudgetReport(self.seconds, self.elapsed(), self.ran_out, list(self.cuts))
