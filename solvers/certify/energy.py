"""Energy figures of a plan, integrated on the interpolant: exactly where the integrand is a
polynomial on every interval (the pieces multiplied out, integrated by their moments), by
Gauss-Legendre per interval otherwise (the positive part; controls on another mesh).

* objective       = integral (X^2 + Y^2 + Z^2) dt                   (paper eq. 15)
* paper_work      = integral X dx + Y dy + Z dpsi                    (paper eq. 31: body-frame
                    forces against earth-frame displacements, as the paper computes it)
* mechanical_work = integral (X u + Y v + Z r) dt                    (power of the inputs)
* positive_work   = integral max(0, X u + Y v + Z r) dt              (energy that must be supplied
                    when nothing is recovered)

In a water current the two works use the velocity through the water, nu_r = nu - J(psi)^T V_c
(the thrusters push against the water, not the ground), integrated by Gauss-Legendre.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from solvers.interpolant import FloatArray, PiecewisePolynomial
from solvers.model.current import WaterCurrent
from solvers.model.vehicle import through_water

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


@lru_cache(maxsize=16)
def _product_scatter(p: int, q: int) -> FloatArray:
    """Matrix S, shape ((p + 1)(q + 1), p + q + 1): the outer product of two coefficient
    vectors (lowest power first), flattened, times S gives their product's coefficients."""
    S = np.zeros(((p + 1) * (q + 1), p + q + 1))
    for j in range(p + 1):
        for m in range(q + 1):
            S[j * (q + 1) + m, j + m] = 1.0
    S.flags.writeable = False
    return S


def _dot_pieces(a: FloatArray, b: FloatArray) -> FloatArray:
    """Per interval, the coefficients of sum_i a_i(s) b_i(s): a shape (N, m, p + 1), b shape
    (N, m, q + 1) -> shape (N, p + q + 1), lowest power first."""
    outer = np.einsum("nip,niq->npq", a, b)
    n, p1, q1 = outer.shape
    return outer.reshape(n, -1) @ _product_scatter(p1 - 1, q1 - 1)


def energy(
    states: PiecewisePolynomial,
    controls: PiecewisePolynomial,
    current: WaterCurrent | None = None,
) -> Energy:
    """The four energy figures of a plan; exact for the polynomial integrands (objective, both
    works) and to quadrature accuracy otherwise (positive_work, and the works in a current).

    On a shared mesh each integrand's pieces are polynomials in s multiplied out from the
    coefficients (``_dot_pieces``) and integrated exactly by their moments (int_0^1 s^j ds =
    1 / (j + 1)), the positive part by the quadrature nodes of :func:`_quadrature` in s;
    otherwise :func:`_energy_by_times` evaluates them at the nodes' times.
    """
    if current is not None or not np.array_equal(states.breaks, controls.breaks):
        return _energy_by_times(states, controls, current)
    h = np.diff(states.breaks)
    tau, x = controls.coeffs, states.coeffs
    dx = x[:, :3, 1:] * np.arange(1, x.shape[2])  # d(x, y, psi)/ds = h d/dt
    squares = _dot_pieces(tau, tau)
    paper = _dot_pieces(tau, dx)  # X dx + Y dy + Z dpsi: h cancels against dt = h ds
    power = _dot_pieces(tau, x[:, 3:6])
    sp, wsp = _local_nodes(_POSITIVE_SUBDIVISIONS)
    power_at = power @ (sp[None, :] ** np.arange(power.shape[1])[:, None])  # (N, P)
    return Energy(
        objective=float(h @ (squares @ _moments(squares.shape[1]))),
        paper_work=float(np.sum(paper @ _moments(paper.shape[1]))),
        mechanical_work=float(h @ (power @ _moments(power.shape[1]))),
        positive_work=float(h @ (np.maximum(power_at, 0.0) @ wsp)),
    )


def _moments(n: int) -> FloatArray:
    """int_0^1 s^j ds = 1 / (j + 1), j = 0 .. n - 1."""
    return 1.0 / np.arange(1, n + 1)


def _through_water(x: FloatArray, t: FloatArray, current: WaterCurrent | None) -> FloatArray:
    """The velocity through the water at states x (6, n) and times t (n,): (3, n)
    (:func:`solvers.model.vehicle.through_water`)."""
    if current is None:
        return x[3:6]
    return np.asarray(through_water(current).map(t.size)(x, t[None, :]), dtype=float)


def _energy_by_times(
    states: PiecewisePolynomial,
    controls: PiecewisePolynomial,
    current: WaterCurrent | None = None,
) -> Energy:
    """:func:`energy` evaluated at quadrature times (controls on another mesh than the
    states', or a current)."""
    t, w = _quadrature(states.breaks, 1)
    tau = controls(t)
    x = states(t)
    x_dot = states(t, 1)
    power = np.sum(tau * _through_water(x, t, current), axis=0)
    tp, wp = _quadrature(states.breaks, _POSITIVE_SUBDIVISIONS)
    taup, xp = controls(tp), states(tp)
    power_p = np.sum(taup * _through_water(xp, tp, current), axis=0)
    return Energy(
        objective=float(w @ np.sum(tau**2, axis=0)),
        paper_work=float(w @ (tau[0] * x_dot[0] + tau[1] * x_dot[1] + tau[2] * x_dot[2])),
        mechanical_work=float(w @ power),
        positive_work=float(wp @ np.maximum(power_p, 0.0)),
    )
