"""The vehicle model: a planar 3-DOF holonomic underwater vehicle in Fossen's notation.

This module is the one source of truth for the dynamics. Collocation, the indirect BVP, the
tracking simulator and the verification all call :func:`dynamics` (or the parts it is built
from); nothing else writes the equations again.

State ``x = [x, y, psi, u, v, r]`` (earth-frame pose eta, body-frame velocity nu) and input
``tau = [X, Y, Z]`` (surge force N, sway force N, yaw moment N m). The model is the paper's
eq. (1),

    M nu_dot + C(nu) nu + D(nu) nu = tau                                      (1)
    eta_dot = J(psi) nu                                                       (9)

with, in the general form of the HTTP contract,

    M     = diag(m11, m22, m33)                                               (5)
    C(nu) = [[0, -ca r, -cb v], [ca r, 0, cc u], [cb v, -cc u, 0]]            (6)
    D(nu) = diag(d1 + q1|u|, d2 + q2|v|, d3 + q3|r|)                          (7)
    J(psi) = [[cos psi, -sin psi, 0], [sin psi, cos psi, 0], [0, 0, 1]]

NEROV (Fossen & Balchen) is m = (205, 265, 80), c = (185, 80, 30), d = (70, 100, 50),
q = (100, 200, 100). Written out this gives

    205 u_dot - 265 v r + (70 + 100|u|) u = X
    265 v_dot + 215 u r + (100 + 200|v|) v = Y
     80 r_dot +  50 u v + (50 + 100|r|) r = Z

In a water current V_c(x, y, t) (earth frame, :mod:`solvers.model.current`) the model is Fossen's
relative-velocity form, with the states u, v, r still over ground:

    nu_r = nu - J(psi)^T [Vx, Vy, 0]
    M nu_r_dot + C(nu_r) nu_r + D(nu_r) nu_r = tau
    eta_dot = J(psi) nu,   nu_dot = nu_r_dot + d/dt [J(psi)^T V_c]

the last derivative taken along the motion: the rotation (psi_dot = r) and the travel through
the field (x_dot, y_dot) and its change in time. In still water nu_r = nu and (1) is unchanged.

Errata resolved (BRIEF.md section 7): the sway Coriolis coefficient is 215 (= 185 + 30, from
eq. 6), not the 210 printed in eq. (8); the signs of eq. (9)'s sway and yaw damping and of its
50 u v term follow eqs. (1), (6), (7) as above; J(psi) is the standard rotation of eq. (9),
not the transpose printed in eq. (2).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import casadi as ca

from solvers.model.current import WaterCurrent, flowing

STATE_NAMES: tuple[str, ...] = ("x", "y", "psi", "u", "v", "r")
INPUT_NAMES: tuple[str, ...] = ("X", "Y", "Z")
N_STATES = 6
N_INPUTS = 3


@dataclass(frozen=True)
class VehicleParams:
    """Coefficients of the 3-DOF model, eqs. (5)-(7).

    Attributes
    ----------
    mass : (m11, m22, m33), rigid body plus added mass, kg and kg m^2; all > 0.
    coriolis : (ca, cb, cc), the entries of C(nu) in eq. (6).
    linear_damping : (d1, d2, d3), the constant part of D(nu).
    quadratic_damping : (q1, q2, q3), the |velocity| part of D(nu).
    """

    mass: tuple[float, float, float]
    coriolis: tuple[float, float, float]
    linear_damping: tuple[float, float, float]
    quadratic_damping: tuple[float, float, float]


NEROV = VehicleParams(
    mass=(205.0, 265.0, 80.0),
    coriolis=(185.0, 80.0, 30.0),
    linear_damping=(70.0, 100.0, 50.0),
    quadratic_damping=(100.0, 200.0, 100.0),
)


def mass_matrix(p: VehicleParams) -> ca.DM:
    """M of eq. (5), shape (3, 3)."""
    return ca.diag(ca.DM(list(p.mass)))


def coriolis_matrix(p: VehicleParams, nu: ca.SX) -> ca.SX:
    """C(nu) of eq. (6), shape (3, 3); skew-symmetric."""
    u, v, r = nu[0], nu[1], nu[2]
    c_a, c_b, c_c = p.coriolis
    return ca.vertcat(
        ca.horzcat(0, -c_a * r, -c_b * v),
        ca.horzcat(c_a * r, 0, c_c * u),
        ca.horzcat(c_b * v, -c_c * u, 0),
    )


def damping_matrix(p: VehicleParams, nu: ca.SX) -> ca.SX:
    """D(nu) of eq. (7), shape (3, 3); diagonal."""
    d, q = p.linear_damping, p.quadratic_damping
    return ca.diag(ca.vertcat(*[d[i] + q[i] * ca.fabs(nu[i]) for i in range(3)]))


def rotation(psi: ca.SX) -> ca.SX:
    """J(psi) of eq. (9), shape (3, 3): eta_dot = J(psi) nu."""
    c, s = ca.cos(psi), ca.sin(psi)
    return ca.vertcat(ca.horzcat(c, -s, 0), ca.horzcat(s, c, 0), ca.horzcat(0, 0, 1))


def rotation_rate(psi: ca.SX) -> ca.SX:
    """dJ/dpsi, shape (3, 3): J_dot = dJ/dpsi r."""
    c, s = ca.cos(psi), ca.sin(psi)
    return ca.vertcat(ca.horzcat(-s, -c, 0), ca.horzcat(c, -s, 0), ca.horzcat(0, 0, 0))


#: The water at the vehicle: the earth-frame current V_c (2,) and its total time derivative
#: along the motion dV_c/dt (2,), m/s and m/s^2; None = still water.
Water = tuple[ca.SX, ca.SX] | None


def field_at(current: WaterCurrent | None, x: ca.SX, t: ca.SX) -> Water:
    """:data:`Water` of a field at the state x (6,) and time t: V_c(x, y, t) and
    dV_c/dt = dV_c/d(x, y) (x_dot, y_dot) + dV_c/dt, the travel over ground eta_dot = J nu."""
    current = flowing(current)
    if current is None:
        return None
    v, gradient, rate = current.symbolic_rates(x[0], x[1], t)
    ground = (rotation(x[2]) @ x[3:6])[0:2]  # (x_dot, y_dot)
    return v, gradient @ ground + rate


def body_current(x: ca.SX, water: Water) -> tuple[ca.SX, ca.SX]:
    """nu_c = J(psi)^T [Vx, Vy, 0] at the state x (6,) and its rate along the motion,
    d/dt [J(psi)^T V_c] = (dJ/dpsi)^T r V_c + J^T dV_c/dt: both (3,), zeros in still water."""
    if water is None:
        return ca.SX.zeros(3), ca.SX.zeros(3)
    psi, r = x[2], x[5]
    v_earth, v_dot = ca.vertcat(water[0], 0), ca.vertcat(water[1], 0)
    J = rotation(psi)
    return J.T @ v_earth, rotation_rate(psi).T @ v_earth * r + J.T @ v_dot


def _state_equation(p: VehicleParams, x: ca.SX, tau: ca.SX, water: Water) -> ca.SX:
    """x_dot (6,) of the model at state x (6,) and input tau (3,) in the given water."""
    eta, nu = x[0:3], x[3:6]
    eta_dot = rotation(eta[2]) @ nu
    nu_c, drift = body_current(x, water)
    nu_r = nu - nu_c if water is not None else nu
    m = ca.DM(list(p.mass))
    nu_dot = (tau - coriolis_matrix(p, nu_r) @ nu_r - damping_matrix(p, nu_r) @ nu_r) / m + drift
    return ca.vertcat(eta_dot, nu_dot)


@lru_cache(maxsize=64)
def dynamics(p: VehicleParams = NEROV, current: WaterCurrent | None = None) -> ca.Function:
    """The state equation x_dot = f(x, tau, t) as a CasADi Function, built once per vehicle
    and current.

    Parameters
    ----------
    p : the vehicle's coefficients (hashable, so the Function is cached per vehicle).
    current : the water's velocity field; None = still water (then t is not used).

    Returns
    -------
    Function ``f(x[6], tau[3], t) -> x_dot[6]`` (t in s), SX inside, so it expands in NLPs and
    can be differentiated symbolically (the costate equations of the indirect method, which
    then see the field's gradient too) and mapped.
    """
    x = ca.SX.sym("x", N_STATES)
    tau = ca.SX.sym("tau", N_INPUTS)
    t = ca.SX.sym("t")
    x_dot = _state_equation(p, x, tau, field_at(current, x, t))
    return ca.Function("f", [x, tau, t], [x_dot], ["x", "tau", "t"], ["x_dot"])


@lru_cache(maxsize=64)
def through_water(current: WaterCurrent | None) -> ca.Function:
    """``nu_r(x[6], t) -> (3,)``: the velocity through the water nu - J(psi)^T V_c (m/s, rad/s)
    at the state x and time t (s); nu itself in still water."""
    x = ca.SX.sym("x", N_STATES)
    t = ca.SX.sym("t")
    nu_c, _ = body_current(x, field_at(current, x, t))
    return ca.Function("through_water", [x, t], [x[3:6] - nu_c], ["x", "t"], ["nu_r"])


#: Rows of the current input of :func:`uniform_dynamics`: (Vx, Vy, dVx/dt, dVy/dt).
N_UNIFORM = 4


@lru_cache(maxsize=16)
def uniform_dynamics(p: VehicleParams = NEROV) -> ca.Function:
    """x_dot = f(x, tau, c) in a current that is uniform in space, given by its values
    c = (Vx, Vy, dVx/dt, dVy/dt) at that time (m/s, m/s^2): the same equations as
    :func:`dynamics`, with the field's numbers as inputs, so one Function (and one NLP, one
    set of shooting functions) serves every uniform current.

    Returns
    -------
    Function ``f(x[6], tau[3], c[4]) -> x_dot[6]``.
    """
    x = ca.SX.sym("x", N_STATES)
    tau = ca.SX.sym("tau", N_INPUTS)
    c = ca.SX.sym("c", N_UNIFORM)
    x_dot = _state_equation(p, x, tau, (c[0:2], c[2:4]))
    return ca.Function("f_uniform", [x, tau, c], [x_dot], ["x", "tau", "c"], ["x_dot"])
