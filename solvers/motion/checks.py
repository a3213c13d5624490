"""One rule for motion laws: a law is plannable when it is proven well behaved on [0, T].

:func:`check_law` judges the function over the whole horizon with the interval machinery of
:mod:`solvers.motion.enclosure`, not at sample times, so a singular point is found wherever
it falls:

* the position is defined and finite, with |p(t)| <= ``MAX_POSITION`` (m): larger values
  would overflow, or ruin the scaling of, the squared distances in the NLP;
* the velocity dp/dt is bounded, with |p'(t)| <= ``MAX_SPEED`` (m/s): the clearance bound
  and the initial guesses use it, and an unbounded one (``sqrt(abs(t - 5))`` at t = 5) is not
  a physical motion;
* the law is continuous (no jump across atan2's branch cut: an obstacle does not teleport).

A branch and bound over time splits the boxes the enclosures cannot settle until each is
proven good, shown bad at its midpoint, or narrower than ``MIN_WIDTH`` of the horizon; one
that is still unsettled then is judged bad there (a singular point or an event too sharp to
tell from one). The error names the law, the quantity, the limit and the time.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from solvers.motion.enclosure import enclose
from solvers.motion.errors import MotionLawError, excerpt
from solvers.motion.law import MotionLaw
from solvers.motion.plan_path import PlanCoordinate
from solvers.motion.track import TrackCoordinate

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

#: Largest |position| of an obstacle centre on [0, T] (m).
MAX_POSITION = 1e6
#: Largest |velocity| of an obstacle centre on [0, T] (m/s).
MAX_SPEED = 1e7
#: Boxes narrower than this fraction of the horizon are not split further.
MIN_WIDTH = 1e-12
_INITIAL_BOXES = 64
_SPLIT = 4
_MAX_LIVE = 50_000


def _hint(source: str, velocity: bool) -> str:
    """A likely cause of a singular point, from the functions the law uses."""
    causes: list[str] = []

    def uses(name: str) -> bool:
        return name in source

    if velocity:
        causes += ["sqrt has an infinite slope at 0"] if uses("sqrt") else []
        causes += ["a fractional power has an infinite slope at 0"] if uses("**") else []
    causes += ["log of a number <= 0"] if uses("log") else []
    causes += ["division by zero"] if uses("/") else []
    causes += ["a pole of tan"] if uses("tan") else []
    causes += ["a negative power of zero"] if uses("**") and not velocity else []
    causes += ["sqrt of a negative number"] if uses("sqrt") and not velocity else []
    causes += ["overflow of exp"] if uses("exp") else []
    return " or ".join(causes) or "overflow"


def _problems(
    law: MotionLaw, lo: FloatArray, hi: FloatArray
) -> tuple[BoolArray, BoolArray, FloatArray, FloatArray]:
    """Per box: (proven good, may jump, position bound, speed bound)."""
    e = enclose(law, lo, hi, derivative=True)
    assert e.dlo is not None and e.dhi is not None  # asked for above
    size = np.maximum(np.abs(e.lo), np.abs(e.hi))
    speed = np.maximum(np.abs(e.dlo), np.abs(e.dhi))
    speed = np.where(np.isnan(speed), np.inf, speed)
    good = ~e.undefined & ~e.jump & (size <= MAX_POSITION) & (speed <= MAX_SPEED)
    return good, e.jump, size, speed


def _point_verdict(law: MotionLaw, t: float) -> str | None:
    """What is wrong at the time t itself, if anything can be shown there."""
    with np.errstate(all="ignore"):
        p = float(law.evaluate(np.array([t]))[0])
        v = float(law.evaluate(np.array([t]), 1)[0])
    if not math.isfinite(p):
        return f"is not finite at t = {t:.6g} s ({_hint(law.source, False)}?)"
    if abs(p) > MAX_POSITION:
        return (
            f"reaches {p:.3g} m at t = {t:.6g} s; obstacle positions must stay within "
            f"±{MAX_POSITION:g} m"
        )
    if not math.isfinite(v):
        return (
            f"has an unbounded velocity at t = {t:.6g} s ({_hint(law.source, True)}?); "
            "obstacle velocities must be finite"
        )
    if abs(v) > MAX_SPEED:
        return (
            f"moves at {v:.3g} m/s at t = {t:.6g} s; obstacle speeds must stay within "
            f"{MAX_SPEED:g} m/s"
        )
    return None


def _unsettled_verdict(law: MotionLaw, t: float, jump: bool, size: float, speed: float) -> str:
    """Why a box that stayed unsettled down to the smallest width is judged bad."""
    if jump:
        return (
            f"may jump near t = {t:.6g} s (atan2 crosses its branch cut, the negative x axis); "
            "obstacle motion must be continuous"
        )
    if not math.isfinite(size):
        return f"is not finite near t = {t:.6g} s ({_hint(law.source, False)}?)"
    if size > MAX_POSITION:
        return (
            f"may exceed ±{MAX_POSITION:g} m near t = {t:.6g} s; obstacle positions must stay "
            "within that"
        )
    if not math.isfinite(speed):
        return (
            f"has an unbounded velocity near t = {t:.6g} s ({_hint(law.source, True)}?); "
            "obstacle velocities must be finite"
        )
    return f"may move faster than {MAX_SPEED:g} m/s near t = {t:.6g} s"


def check_law(law: MotionLaw | TrackCoordinate | PlanCoordinate, horizon: float) -> None:
    """Prove a law plannable on [0, horizon] (see the module docstring); a sampled track by
    :func:`_check_track`, a vehicle's plan by its own check (finite: it is a plan's).

    Raises
    ------
    MotionLawError
        naming the law, the quantity, the limit and the (first) time where it fails.
    ValueError
        ``horizon`` is not finite and > 0.
    """
    if not (math.isfinite(horizon) and horizon > 0):
        raise ValueError(f"horizon must be finite and > 0, got {horizon}")
    if isinstance(law, TrackCoordinate):
        _check_track(law, horizon)
        return
    if isinstance(law, PlanCoordinate):
        law.check(horizon)
        return
    if law.is_constant:
        return
    edges = np.linspace(0.0, horizon, _INITIAL_BOXES + 1)
    lo, hi = edges[:-1], edges[1:]
    min_width = MIN_WIDTH * horizon
    while lo.size:
        good, jump, size, speed = _problems(law, lo, hi)
        order = np.argsort(lo)
        for i in order[~good[order]]:
            # the earliest box that is not proven good: a definite fault at its midpoint?
            verdict = _point_verdict(law, float(0.5 * (lo[i] + hi[i])))
            if verdict is None and hi[i] - lo[i] <= min_width:
                verdict = _unsettled_verdict(
                    law, float(0.5 * (lo[i] + hi[i])), bool(jump[i]), size[i], speed[i]
                )
            if verdict is not None:
                raise MotionLawError(f"motion law {excerpt(law.source)} {verdict}")
            break  # only the earliest; the others are split below
        bad = ~good
        if np.count_nonzero(bad) * _SPLIT > _MAX_LIVE:
            t = float(lo[bad].min())
            raise MotionLawError(
                f"motion law {excerpt(law.source)} cannot be proven finite and continuous on "
                f"[0, {horizon:g}] s (too irregular to bound from t = {t:.6g} s on)"
            )
        frac = np.arange(_SPLIT + 1) / _SPLIT
        split = lo[bad][:, None] + (hi[bad] - lo[bad])[:, None] * frac[None, :]
        split[:, -1] = hi[bad]
        lo, hi = split[:, :-1].ravel(), split[:, 1:].ravel()


def _check_track(track: TrackCoordinate, horizon: float) -> None:
    """A track covers [0, horizon] (or extrapolates) and, by one rigorous enclosure over the
    whole horizon, keeps within ``MAX_POSITION`` and ``MAX_SPEED`` (it is C1: no jumps)."""
    track.check(horizon)
    e = track.enclose(np.array([0.0]), np.array([horizon]), derivative=True)
    assert e.dlo is not None and e.dhi is not None
    size = max(abs(float(e.lo[0])), abs(float(e.hi[0])))
    speed = max(abs(float(e.dlo[0])), abs(float(e.dhi[0])))
    if not size <= MAX_POSITION:
        raise MotionLawError(f"the track's interpolant may exceed |p| = {MAX_POSITION:g} m")
    if not speed <= MAX_SPEED:
        raise MotionLawError(f"the track's interpolant may move faster than {MAX_SPEED:g} m/s")
