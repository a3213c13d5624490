"""Newton's method with a backtracking line search, one iteration at a time under a budget.

The same iteration as CasADi's ``rootfinder`` plugin "newton" with ``line_search`` (it used
to run it): stop when max |r| <= abstol or max |dx| <= abstol_step; else try x - alpha dx,
alpha = 1, 1/2, ..., accepting the first with max |r_trial| <= (1 - alpha / 2) max |r|, and
fail when alpha max |dx| <= abstol_step. Here the residual and the step are callables, so a
converged iterate costs no Jacobian, and the budget is asked before every step (none starts
that is expected to end past the deadline, as long as the last one took).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from solvers.budget import Budget

FloatArray = NDArray[np.float64]


@dataclass
class NewtonOutcome:
    """Result of :func:`newton`.

    Attributes
    ----------
    w : the last accepted iterate (the start when none was).
    success : max |r| (or the step) met its tolerance.
    iterations : iterations counted as CasADi's Newton counts them (the converged one too).
    status : "success", "max_iteration_reached", "line_search_failed", "not_finite" or
        "budget".
    step_seconds : duration of the last step (0 when none was taken).
    """

    w: FloatArray
    success: bool
    iterations: int
    status: str
    step_seconds: float = 0.0


def newton(
    residual: Callable[[FloatArray], FloatArray],
    step: Callable[[FloatArray, FloatArray], FloatArray],
    w0: FloatArray,
    budget: Budget,
    *,
    max_iter: int,
    abstol: float,
    abstol_step: float = 1e-12,
    first_step_seconds: float = 0.0,
) -> NewtonOutcome:
    """Solve r(w) = 0 from w0.

    Parameters
    ----------
    residual : w (n,) -> r (n,).
    step : (w, r) -> dx (n,) with J(w) dx = r.
    budget : asked before every step; a refused step is recorded as a cut.
    first_step_seconds : expected duration of the first step (0: always allowed).
    """
    w = np.asarray(w0, dtype=float)
    r = residual(w)
    last = first_step_seconds
    for it in range(1, max_iter + 1):
        norm = float(np.max(np.abs(r))) if r.size else 0.0
        if not np.isfinite(norm):
            return NewtonOutcome(w, False, it, "not_finite", last)
        if norm <= abstol:
            return NewtonOutcome(w, True, it, "success", last)
        if it > 1 and not budget.allows(last):
            budget.cut("indirect: Newton", iterations=it - 1)
            return NewtonOutcome(w, False, it - 1, "budget", last)
        t0 = time.perf_counter()
        dx = step(w, r)
        size = float(np.max(np.abs(dx)))
        if not np.isfinite(size):
            return NewtonOutcome(w, False, it, "not_finite", time.perf_counter() - t0)
        if size <= abstol_step:
            return NewtonOutcome(w, True, it, "success", time.perf_counter() - t0)
        alpha = 1.0
        while True:
            trial = w - alpha * dx
            r_trial = residual(trial)
            norm_trial = float(np.max(np.abs(r_trial)))
            if norm_trial <= (1 - alpha / 2) * norm:  # False for nan
                w, r = trial, r_trial
                break
            if alpha * size <= abstol_step:
                return NewtonOutcome(w, False, it, "line_search_failed", time.perf_counter() - t0)
            alpha *= 0.5
        last = time.perf_counter() - t0
    return NewtonOutcome(w, False, max_iter, "max_iteration_reached", last)
