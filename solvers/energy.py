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
from functools import lru_cache

import numpy as np

from solvers.interpolant import FloatArray, PiecewisePolynomial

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


@lru_cache(maxsize=4)
def _local_nodes(subdivisions: int) -> tuple[FloatArray, FloatArray]:
    """The quadrature nodes of :func:`_quadrature` in every interval's local coordinate s
    (the same for every interval), shape (subdivisions * _GAUSS_POINTS,), and their weights
    as fractions of the interval's length."""
    x, w = np.polynomial.legendre.leggauss(_GAUSS_POINTS)
    frac = np.arange(subdivisions) / subdivisions
    s = (frac[:, None] + 0.5 * (x[None, :] + 1) / subdivisions).ravel()
    weights = np.tile(0.5 * w / subdivisions, subdivisions)
    s.flags.writeable = weights.flags.writeable = False  # shared by every call
    return s, weights


def _at_nodes(pp: PiecewisePolynomial, s: FloatArray, derivative: int = 0) -> FloatArray:
    """pp (or its first time derivative) at local coordinates ``s`` of every interval, shape
    (dim, N * len(s)), interval by interval: the values at the times of :func:`_quadrature`,
    without locating each time (one product with the nodes' powers)."""
    c = pp.coeffs
    if derivative:
        h = np.diff(pp.breaks)
        c = c[:, :, 1:] * np.arange(1, c.shape[2]) / h[:, None, None]
    powers = s[None, :] ** np.arange(c.shape[2])[:, None]  # (deg + 1, P)
    values = (c.reshape(-1, c.shape[2]) @ powers).reshape(c.shape[0], c.shape[1], -1)
    return values.transpose(1, 0, 2).reshape(c.shape[1], -1)


def energy(states: PiecewisePolynomial, controls: PiecewisePolynomial) -> Energy:
    """The four energy figures of a plan; exact for the polynomial integrands (objective) and
    to quadrature accuracy otherwise."""
    if not np.array_equal(states.breaks, controls.breaks):
        return _energy_by_times(states, controls)
    h = np.diff(states.breaks)
    s, ws = _local_nodes(1)
    w = (h[:, None] * ws[None, :]).ravel()
    tau, x, x_dot = _at_nodes(controls, s), _at_nodes(states, s), _at_nodes(states, s, 1)
    power = tau[0] * x[3] + tau[1] * x[4] + tau[2] * x[5]
    sp, wsp = _local_nodes(_POSITIVE_SUBDIVISIONS)
    wp = (h[:, None] * wsp[None, :]).ravel()
    taup, xp = _at_nodes(controls, sp), _at_nodes(states, sp)
    power_p = taup[0] * xp[3] + taup[1] * xp[4] + taup[2] * xp[5]
    return Energy(
        objective=float(w @ np.sum(tau**2, axis=0)),
        paper_work=float(w @ (tau[0] * x_dot[0] + tau[1] * x_dot[1] + tau[2] * x_dot[2])),
        mechanical_work=float(w @ power),
        positive_work=float(wp @ np.maximum(power_p, 0.0)),
    )


def _energy_by_times(states: PiecewisePolynomial, controls: PiecewisePolynomial) -> Energy:
    """:func:`energy` for controls on another mesh than the states' (evaluated at times)."""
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
