"""The sampled finiteness check of a motion law and its first two derivatives over a horizon.

The check is on a uniform sample of the interval, so a singularity between two samples can be
missed; a message names the quantity, the first bad time and a likely cause, guessed from the
names and operators the law's text uses.
"""

from __future__ import annotations

import math
import re

import numpy as np

from solvers.motion.errors import MotionLawError, excerpt
from solvers.motion.law import MotionLaw

_QUANTITIES = ("value", "first derivative (velocity)", "second derivative (acceleration)")
_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


def check_finite(law: MotionLaw, horizon: float, samples: int = 2001) -> None:
    """Check that a law and its first two derivatives are finite on ``[0, horizon]``.

    The check is on a uniform sample of the interval, so a singularity between two samples
    (e.g. ``1/(t - 1.2345)``) can be missed.

    Parameters
    ----------
    law : MotionLaw
        The law to check.
    horizon : float
        End of the time interval, s (finite, >= 0).
    samples : int
        Number of uniformly spaced sample times, including both ends (>= 2).

    Raises
    ------
    MotionLawError
        The value, dp/dt or d2p/dt2 is NaN or infinite at a sample; the message names the
        quantity, the first such time and a likely cause.
    ValueError
        ``horizon`` or ``samples`` is invalid.
    """
    if not (math.isfinite(horizon) and horizon >= 0):
        raise ValueError(f"horizon must be finite and >= 0, got {horizon}")
    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 2:
        raise ValueError(f"samples must be an integer >= 2, got {samples!r}")
    times = np.linspace(0.0, float(horizon), samples)
    for order in (0, 1, 2):
        values = law.evaluate(times, order)
        bad = ~np.isfinite(values)
        if bad.any():
            i = int(np.argmax(bad))
            what = _QUANTITIES[order]
            hint = _non_finite_hint(law.source, order, bool(np.isnan(values[i])))
            message = (
                f"the {what} of motion law {excerpt(law.source)} is not finite at "
                f"t = {times[i]:.6g} s ({hint}?)"
            )
            if order:
                message += "; obstacle velocity and acceleration must be finite"
            raise MotionLawError(message)


def _non_finite_hint(source: str, order: int, is_nan: bool) -> str:
    """A likely cause of a non-finite sample, from what the law uses."""
    names = set(_IDENTIFIER.findall(source))
    power = "**" in source
    division = "/" in source
    causes: list[str] = []
    if order == 0 and is_nan:
        causes += ["log of a negative number"] if "log" in names else []
        causes += ["sqrt of a negative number"] if "sqrt" in names else []
        causes += ["a fractional power of a negative number"] if power else []
        causes = causes or ["an operation on an overflowed value"]
    elif order == 0:
        causes += ["log of zero"] if "log" in names else []
        causes += ["division by zero"] if division else []
        causes += ["a negative power of zero"] if power else []
        causes += ["tan at an odd multiple of pi/2"] if "tan" in names else []
        causes += ["overflow of exp"] if "exp" in names else []
        causes = causes or ["overflow"]
    else:
        causes += ["sqrt has an infinite slope at 0"] if "sqrt" in names else []
        causes += ["a fractional power has an infinite slope at 0"] if power else []
        causes += ["log near zero"] if "log" in names else []
        causes += ["division by zero"] if division else []
        causes += ["atan2 at (0, 0)"] if "atan2" in names else []
        causes += ["overflow of exp"] if "exp" in names else []
        causes = causes or ["overflow"]
    return " or ".join(causes)
