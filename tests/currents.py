"""Independent oracles for planning in a water current (no project code is used here).

* :func:`min_energy_axis`: the closed form of one axis of a vehicle with equal surge and sway
  mass m, linear damping d and no Coriolis or quadratic damping, holding psi = 0, r = 0, in a
  uniform steady current component c: ``m x'' + d (x' - c) = F``. With z = (x, x'),

      z' = A z + B F + g,   A = [[0, 1], [0, -d/m]],  B = [0, 1/m]^T,  g = [0, d c / m]^T,

  the least integral of F^2 dt from z0 to zT in time T is ``J = delta^T W^-1 delta``, with the
  controllability Gramian ``W = int_0^T e^{A s} B B^T e^{A^T s} ds`` and the miss of the free
  motion ``delta = zT - (e^{AT} z0 + int_0^T e^{A(T-s)} g ds)``; the optimal control is
  ``F*(s) = B^T e^{A^T (T-s)} W^-1 delta``. W and the drift integral are read off matrix
  exponentials of block matrices (Van Loan, 1978).
* :func:`relative_velocity_rhs`: Fossen's relative-velocity model written out again in numpy,
  for re-simulating returned controls with scipy: nu_r = nu - R(psi)^T [Vx, Vy, 0],
  M nu_r' + C(nu_r) nu_r + D(nu_r) nu_r = tau, eta' = R(psi) nu,
  nu' = nu_r' + d/dt[R(psi)^T V_c] along the motion.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import expm

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class AxisOptimum:
    """The minimum-energy solution of one axis.

    Attributes
    ----------
    cost : least integral of F^2 dt, N^2 s.
    gramian : W, shape (2, 2).
    miss : delta, shape (2,) (m, m/s).
    a, b : the system matrices A (2, 2) and B (2,).
    horizon : T, s.
    """

    cost: float
    gramian: FloatArray
    miss: FloatArray
    a: FloatArray
    b: FloatArray
    horizon: float

    def control(self, t: FloatArray) -> FloatArray:
        """F*(t), shape (n,), N, at times t of shape (n,) in [0, T]."""
        costate = np.linalg.solve(self.gramian, self.miss)
        return np.array(
            [self.b @ expm(self.a.T * (self.horizon - s)) @ costate for s in np.atleast_1d(t)]
        )


def min_energy_axis(
    mass: float, damping: float, current: float, z0: tuple[float, float],
    zT: tuple[float, float], horizon: float,
) -> AxisOptimum:  # fmt: skip
    """The closed form of ``m x'' + d (x' - c) = F`` from z0 = (x, x') to zT in ``horizon`` s.

    Parameters
    ----------
    mass : m, kg. damping : d, N s/m (>= 0). current : c, m/s.
    z0, zT : (position m, velocity m/s) at t = 0 and t = T, over ground.
    horizon : T, s.
    """
    a = np.array([[0.0, 1.0], [0.0, -damping / mass]])
    b = np.array([0.0, 1.0 / mass])
    g = np.array([0.0, damping * current / mass])
    # Van Loan: expm([[-A, B B^T], [0, A^T]] T) = [[., F12], [0, F22]], W = F22^T F12
    block = np.zeros((4, 4))
    block[:2, :2], block[:2, 2:], block[2:, 2:] = -a, np.outer(b, b), a.T
    e = expm(block * horizon)
    gramian = e[2:, 2:].T @ e[:2, 2:]
    # the free motion with the drift: expm([[A, g], [0, 0]] T) = [[e^{AT}, int e^{A s} g ds], ..]
    aug = np.zeros((3, 3))
    aug[:2, :2], aug[:2, 2] = a, g
    ea = expm(aug * horizon)
    free = ea[:2, :2] @ np.asarray(z0, float) + ea[:2, 2]
    miss = np.asarray(zT, float) - free
    cost = float(miss @ np.linalg.solve(gramian, miss))
    return AxisOptimum(cost, gramian, miss, a, b, horizon)


def min_energy_plane(
    mass: float, damping: float, current: tuple[float, float], start: tuple[float, ...],
    goal: tuple[float, ...], horizon: float,
) -> tuple[AxisOptimum, AxisOptimum]:  # fmt: skip
    """Both axes of a psi = 0 plan from ``start`` to ``goal`` (states [x, y, psi, u, v, r] with
    psi = r = 0) in the uniform current (cx, cy): the x axis and the y axis. J = sum of costs."""
    ox = min_energy_axis(
        mass, damping, current[0], (start[0], start[3]), (goal[0], goal[3]), horizon
    )
    oy = min_energy_axis(
        mass, damping, current[1], (start[1], start[4]), (goal[1], goal[4]), horizon
    )
    return ox, oy


#: NEROV's coefficients (solvers/model/vehicle.py's docstring): M, C(nu)'s entries, D(nu)'s.
NEROV_MASS = np.array([205.0, 265.0, 80.0])
NEROV_CORIOLIS = (185.0, 80.0, 30.0)
NEROV_LINEAR = np.array([70.0, 100.0, 50.0])
NEROV_QUADRATIC = np.array([100.0, 200.0, 100.0])

#: A current field: (x, y, t) -> (V (2,), dV/d(x, y) (2, 2), dV/dt (2,)).
Field = Callable[[float, float, float], tuple[FloatArray, FloatArray, FloatArray]]


def still_water(x: float, y: float, t: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    """No current."""
    return np.zeros(2), np.zeros((2, 2)), np.zeros(2)


def relative_velocity_rhs(
    field: Field, tau: Callable[[float], FloatArray], mass: FloatArray = NEROV_MASS,
    coriolis: tuple[float, float, float] = NEROV_CORIOLIS,
    linear: FloatArray = NEROV_LINEAR, quadratic: FloatArray = NEROV_QUADRATIC,
) -> Callable[[float, FloatArray], FloatArray]:  # fmt: skip
    """The right-hand side s' = rhs(t, s) of the 3-DOF model in a current, for solve_ivp.

    State s = [x, y, psi, u, v, r] (pose earth frame, velocity body frame over ground); tau(t)
    the controls [X, Y, Z] (3,). C(nu_r) = [[0, -ca r, -cb v], [ca r, 0, cc u], [cb v, -cc u, 0]]
    and D(nu_r) = diag(d + q |nu_r|) at the relative velocity (the yaw rate is its own)."""
    ca_, cb_, cc_ = coriolis

    def rhs(t: float, s: FloatArray) -> FloatArray:
        x, y, psi, u, v, r = s
        c, sn = np.cos(psi), np.sin(psi)
        rot = np.array([[c, -sn], [sn, c]])  # body -> earth, planar part of R(psi)
        vel, jac, dvdt = field(x, y, t)
        ur, vr = np.array([u, v]) - rot.T @ vel
        nu_r = np.array([ur, vr, r])
        coriolis_m = np.array(
            [[0.0, -ca_ * r, -cb_ * vr], [ca_ * r, 0.0, cc_ * ur], [cb_ * vr, -cc_ * ur, 0.0]]
        )
        damping = linear + quadratic * np.abs(nu_r)
        nu_r_dot = (tau(t) - coriolis_m @ nu_r - damping * nu_r) / mass
        ground = rot @ np.array([u, v])  # (x', y')
        drot_t = np.array([[-sn, c], [-c, -sn]])  # d R^T / d psi
        carried = drot_t @ vel * r + rot.T @ (jac @ ground + dvdt)  # d/dt [R^T V_c]
        return np.concatenate([ground, [r], nu_r_dot + np.append(carried, 0.0)])

    return rhs
