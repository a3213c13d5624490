"""Energy figures of a plan, integrated exactly on the interpolant (Gauss-Legendre per interval).

* objective       = integral (X^2 + Y^2 + Z^2) dt                   (paper eq. 15)
* paper_work      = integral X dx + Y dy + Z dpsi                    (paper eq. 31: body-frame
                    forces against earth-frame displacements, as the paper computes it)
* mechanical_work = integral (X u + Y v + Z r) dt                    (power of the inputs)
* positive_work   = integral max(0, X u + Y v + Z r) dt              (energy that must be supplied
                    when nothing is recovered)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from solvers.interpolant import PiecewisePolynomial

_GAUSS_POINTS = 8
_POSITIVE_SUBDIVISIONS = 8


@dataclass(frozen=True)
class Energy:
    objective: float
    paper_work: float
    mechanical_work: float
    positive_work: float


def _quadrature(breaks: np.ndarray, subdivisions: int) -> tuple[np.ndarray, np.ndarray]:
    x, w = np.polynomial.legendre.leggauss(_GAUSS_POINTS)
    frac = np.arange(subdivisions) / subdivisions
    inner = breaks[:-1, None] + np.diff(breaks)[:, None] * frac[None, :]
    edges = np.concatenate([inner.ravel(), breaks[-1:]])
    a, b = edges[:-1], edges[1:]
    t = (0.5 * (b - a)[:, None] * (x[None, :] + 1) + a[:, None]).ravel()
    weights = (0.5 * (b - a)[:, None] * w[None, :]).ravel()
    return t, weights


def energy(states: PiecewisePolynomial, controls: PiecewisePolynomial) -> Energy:
    """The four energy figures of a plan; exact for the polynomial integrands (objective) and
    to quadrature accuracy otherwise."""
    t, w = _quadrature(states.breaks, 1)
    tau = controls(t)
    x = states(t)
    x_dot = states(t, 1)
    power = tau[0] * x[3] + tau[1] * x[4] + tau[2] * x[5]
    tp, wp = _quadrature(states.breaks, _POSITIVE_SUBDIVISIONS)
    taup, xp = controls(tp), states(tp)
    power_p = taup[0] * xp[3] + taup[1] * xp[4] + taup[2] * xp[5]
    return Energy(
        objective=float(w @ np.sum(tau**2, axis=0)),
        paper_work=float(w @ (tau[0] * x_dot[0] + tau[1] * x_dot[1] + tau[2] * x_dot[2])),
        mechanical_work=float(w @ power),
        positive_work=float(wp @ np.maximum(power_p, 0.0)),
    )
