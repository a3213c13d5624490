"""Closed-loop tracking of a plan: the Slotine-Li controller of the paper's section 4.

The controller (Fossen's book; the paper's eqs. 32-37, errata 4) is

    eta_tilde     = eta - eta_d
    eta_tilde_dot = J(psi) nu - eta_d_dot
    s             = eta_tilde_dot + Lambda eta_tilde                            (32)
    eta_r_dot     = eta_d_dot - Lambda eta_tilde                                (33)
    eta_r_ddot    = eta_d_ddot - Lambda eta_tilde_dot
    nu_r          = J^-1 eta_r_dot                                              (34)
    nu_r_dot      = J^-1 (eta_r_ddot - J_dot nu_r),  J_dot = dJ/dpsi r          (35)
    tau           = M nu_r_dot + C(nu) nu_r + D(nu) nu_r - J^T K_d s            (36)

built from the pieces of :mod:`solvers.vehicle` (the one source of truth of the dynamics), and
the plant is :func:`solvers.vehicle.dynamics` of the (possibly different) plant parameters.

The closed loop is integrated with classical RK4 at a fixed step (the last step shortened to
land on the horizon); the inputs are computed at the start of each step and held over it (zero
order hold), optionally saturated. One RK4 step of the closed loop (controller, saturation and
four plant evaluations) is a single CasADi Function, folded over the whole horizon with
``mapaccum``, so a 700-step simulation is one call into compiled CasADi code.

With an earth-frame current (Vx, Vy) the plant state holds the water-relative velocity nu_rel:
the kinetics are f(x_rel, tau)[3:6] and the kinematics f(x_rel, tau)[0:3] + [Vx, Vy, 0]. The
controller sees the ground velocity nu = nu_rel + J^T [Vx, Vy, 0] (a DVL in bottom lock) and
keeps its nominal, current-free model.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Literal

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from solvers.interpolant import PiecewisePolynomial
from solvers.motion import MotionLaw
from solvers.vehicle import (
    N_INPUTS,
    N_STATES,
    NEROV,
    VehicleParams,
    coriolis_matrix,
    damping_matrix,
    dynamics,
    mass_matrix,
    rotation,
)

FloatArray = NDArray[np.float64]
Reference = Literal["smooth", "ramps"]

_GAUSS_POINTS = 8


@dataclass(frozen=True)
class TrackingResult:
    """Outcome of :func:`track`.

    Attributes
    ----------
    t : shape (n,), the step start times and the horizon T (n = steps + 1).
    states : shape (6, n), closed-loop [x, y, psi, u, v, r]; u, v, r are the body-frame
        velocity over ground (with a current, the plant integrates the water-relative one).
    controls : shape (3, n), the applied (held, saturated) inputs at the step starts; the last
        column is the value the controller would apply at T.
    rms_position_error, max_position_error, final_position_error : m, distance from the plan's
        own (smooth) position, whatever reference the controller was fed.
    rms_heading_error, max_heading_error : rad, heading error wrapped to [-pi, pi).
    energy_spent : integral tau' tau dt of the applied inputs (exact for the zero-order hold:
        sum over steps of |tau_k|^2 dt_k).
    planned_energy : as passed, else integral tau_ff' tau_ff dt of the model's feed-forward
        along the plan (its inverse dynamics; equals the plan's objective for a plan that
        satisfies the model's dynamics).
    saturation_fraction : fraction of the steps with at least one input saturated.
    max_input_jump : largest |tau_{k+1} - tau_k| between consecutive samples, over components
        (N or N m).
    reference : "smooth" or "ramps", the reference the controller was fed.
    """

    t: FloatArray
    states: FloatArray
    controls: FloatArray
    rms_position_error: float
    max_position_error: float
    final_position_error: float
    rms_heading_error: float
    max_heading_error: float
    energy_spent: float
    planned_energy: float
    saturation_fraction: float
    max_input_jump: float
    reference: Reference


# --------------------------------------------------------------------------- CasADi functions
@lru_cache(maxsize=32)
def controller(model: VehicleParams = NEROV) -> ca.Function:
    """The Slotine-Li control law of the nominal ``model`` as a CasADi Function (built once).

    Returns
    -------
    Function ``controller(x[6], eta_d[3], eta_d_dot[3], eta_d_ddot[3], Lambda[3], Kd[3])
    -> tau[3]``; x = [eta, nu] with nu the body-frame velocity over ground, Lambda and Kd the
    diagonals of the bandwidth and gain matrices.
    """
    x = ca.SX.sym("x", N_STATES)
    eta_d = ca.SX.sym("eta_d", 3)
    eta_d_dot = ca.SX.sym("eta_d_dot", 3)
    eta_d_ddot = ca.SX.sym("eta_d_ddot", 3)
    lam = ca.SX.sym("Lambda", 3)
    kd = ca.SX.sym("Kd", 3)
    eta, nu = x[0:3], x[3:6]
    psi, r = eta[2], nu[2]
    J = rotation(psi)
    J_dot = ca.jacobian(ca.vec(J), psi).reshape((3, 3)) * r
    eta_tilde = eta - eta_d
    eta_tilde_dot = J @ nu - eta_d_dot
    s = eta_tilde_dot + lam * eta_tilde
    eta_r_dot = eta_d_dot - lam * eta_tilde
    eta_r_ddot = eta_d_ddot - lam * eta_tilde_dot
    nu_r = J.T @ eta_r_dot
    nu_r_dot = J.T @ (eta_r_ddot - J_dot @ nu_r)
    tau = (
        mass_matrix(model) @ nu_r_dot
        + coriolis_matrix(model, nu) @ nu_r
        + damping_matrix(model, nu) @ nu_r
        - J.T @ (kd * s)
    )
    return ca.Function(
        "controller",
        [x, eta_d, eta_d_dot, eta_d_ddot, lam, kd],
        [tau],
        ["x", "eta_d", "eta_d_dot", "eta_d_ddot", "Lambda", "Kd"],
        ["tau"],
    )


@lru_cache(maxsize=32)
def closed_loop_step(model: VehicleParams = NEROV, plant: VehicleParams = NEROV) -> ca.Function:
    """One RK4 step of the closed loop under zero-order hold, as one CasADi Function.

    Returns
    -------
    Function ``step(x_rel[6], ref[9], current[6], h, Lambda[3], Kd[3], lo[3], hi[3])
    -> (x_next[6], tau[3], tau_raw[3])``: x_rel = [eta, nu_rel] the plant state, ref =
    [eta_d, eta_d_dot, eta_d_ddot] at the step start, current = [Vx, Vy] at t, t + h/2 and
    t + h, lo/hi the input limits (+-inf for none); tau is the saturated, applied input and
    tau_raw the controller's demand.
    """
    x = ca.SX.sym("x_rel", N_STATES)
    ref = ca.SX.sym("ref", 9)
    cur = ca.SX.sym("current", 6)
    h = ca.SX.sym("h")
    lam = ca.SX.sym("Lambda", 3)
    kd = ca.SX.sym("Kd", 3)
    lo = ca.SX.sym("lo", N_INPUTS)
    hi = ca.SX.sym("hi", N_INPUTS)
    f = dynamics(plant)
    ctrl = controller(model)

    def earth(k: int) -> ca.SX:
        return ca.vertcat(cur[2 * k], cur[2 * k + 1], 0)

    # the controller sees the velocity over ground
    nu_ground = x[3:6] + rotation(x[2]).T @ earth(0)
    tau_raw = ctrl(ca.vertcat(x[0:3], nu_ground), ref[0:3], ref[3:6], ref[6:9], lam, kd)
    tau = ca.fmin(ca.fmax(tau_raw, lo), hi)

    def rhs(xx: ca.SX, k: int) -> ca.SX:
        dx = f(xx, tau, 0)
        return ca.vertcat(dx[0:3] + earth(k), dx[3:6])

    k1 = rhs(x, 0)
    k2 = rhs(x + h / 2 * k1, 1)
    k3 = rhs(x + h / 2 * k2, 1)
    k4 = rhs(x + h * k3, 2)
    x_next = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function(
        "closed_loop_step",
        [x, ref, cur, h, lam, kd, lo, hi],
        [x_next, tau, tau_raw],
        ["x_rel", "ref", "current", "h", "Lambda", "Kd", "lo", "hi"],
        ["x_next", "tau", "tau_raw"],
    )


@lru_cache(maxsize=64)
def _simulator(model: VehicleParams, plant: VehicleParams, steps: int) -> ca.Function:
    """:func:`closed_loop_step` folded over ``steps`` steps (the state is accumulated)."""
    return closed_loop_step(model, plant).mapaccum("closed_loop", steps)


# --------------------------------------------------------------------------------- references
def _smooth_reference(eta_pp: PiecewisePolynomial, t: FloatArray) -> FloatArray:
    """[eta_d; eta_d_dot; eta_d_ddot] at times t, shape (9, n), from the plan's interpolant."""
    return np.vstack([eta_pp(t), eta_pp(t, 1), eta_pp(t, 2)])


def _ramp_reference(eta_pp: PiecewisePolynomial, t: FloatArray, segments: int) -> FloatArray:
    """The paper's reference: eta_d through ``segments`` straight ramps in time, shape (9, n).

    eta_d interpolates the plan linearly between segments + 1 equally spaced times, eta_d_dot
    is the slope of the ramp containing t (the later one at a join), eta_d_ddot = 0.
    """
    knots = np.linspace(eta_pp.t0, eta_pp.tf, segments + 1)
    values = eta_pp(knots)  # (3, segments + 1)
    slopes = np.diff(values, axis=1) / np.diff(knots)  # (3, segments)
    j = np.clip(np.searchsorted(knots, t, side="right") - 1, 0, segments - 1)
    eta_d = values[:, j] + slopes[:, j] * (t - knots[j])
    return np.vstack([eta_d, slopes[:, j], np.zeros_like(eta_d)])


def _law_values(law: MotionLaw | float, t: FloatArray) -> FloatArray:
    if isinstance(law, MotionLaw):
        return np.asarray(law.evaluate(t, 0), dtype=float)
    return np.full(t.shape, float(law))


def _feedforward_energy(
    eta_pp: PiecewisePolynomial, model: VehicleParams, lam: FloatArray, kd: FloatArray
) -> float:
    """integral |tau_ff|^2 dt along the plan: the controller with zero tracking error."""
    xg, wg = np.polynomial.legendre.leggauss(_GAUSS_POINTS)
    a, b = eta_pp.breaks[:-1], eta_pp.breaks[1:]
    t = (0.5 * (b - a)[:, None] * (xg[None, :] + 1) + a[:, None]).ravel()
    w = (0.5 * (b - a)[:, None] * wg[None, :]).ravel()
    ref = _smooth_reference(eta_pp, t)
    c, s = np.cos(ref[2]), np.sin(ref[2])
    nu = np.vstack([c * ref[3] + s * ref[4], -s * ref[3] + c * ref[4], ref[5]])
    n = t.size
    tau = np.asarray(
        controller(model).map(n)(
            np.vstack([ref[0:3], nu]),
            ref[0:3],
            ref[3:6],
            ref[6:9],
            np.tile(lam[:, None], n),
            np.tile(kd[:, None], n),
        )
    )
    return float(w @ np.sum(tau**2, axis=0))


# ------------------------------------------------------------------------------------- track
def _positive_vector(name: str, value: float | Sequence[float]) -> FloatArray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(3, float(arr))
    if arr.shape != (3,):
        raise ValueError(f"{name}: expected a number or 3 numbers, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)) or np.any(arr <= 0):
        raise ValueError(f"{name}: expected finite values > 0, got {arr.tolist()}")
    return arr


def _checked_arguments(
    states: PiecewisePolynomial,
    start: Sequence[float],
    bandwidth: float | Sequence[float],
    kd: Sequence[float],
    dt: float,
    reference: str,
    segments: int,
    limits: tuple[float | None, float | None, float | None],
    initial_offset: tuple[float, float, float],
    current: tuple[MotionLaw | float, MotionLaw | float] | None,
    planned_energy: float | None,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """:func:`track`'s arguments checked: the start state (6,), Lambda (3,), K_d (3,), the
    input limits (3,) (inf: none) and the initial offset (3,); ValueError naming the
    offending argument."""
    if states.dim < 3:
        raise ValueError(f"states: expected a plan of dim >= 3, got {states.dim}")
    x0 = np.asarray(start, dtype=float)
    if x0.shape != (N_STATES,) or not np.all(np.isfinite(x0)):
        raise ValueError(f"start: expected {N_STATES} finite numbers, got {list(start)}")
    t0, tf = states.t0, states.tf
    horizon = tf - t0
    if not (math.isfinite(dt) and 0 < dt <= horizon):
        raise ValueError(f"dt: expected 0 < dt <= horizon ({horizon}), got {dt}")
    lam = _positive_vector("bandwidth", bandwidth)
    kd_arr = _positive_vector("kd", kd)
    if reference not in ("smooth", "ramps"):
        raise ValueError(f"reference: expected 'smooth' or 'ramps', got {reference!r}")
    if isinstance(segments, bool) or not isinstance(segments, int) or segments < 1:
        raise ValueError(f"segments: expected an integer >= 1, got {segments!r}")
    if len(limits) != 3:
        raise ValueError(f"limits: expected 3 entries, got {len(limits)}")
    hi = np.full(3, np.inf)
    for i, b in enumerate(limits):
        if b is not None:
            if not (math.isfinite(b) and b > 0):
                raise ValueError(f"limits: expected None or a finite bound > 0, got {b}")
            hi[i] = float(b)
    offset = np.asarray(initial_offset, dtype=float)
    if offset.shape != (3,) or not np.all(np.isfinite(offset)):
        raise ValueError(f"initial_offset: expected 3 finite numbers, got {initial_offset}")
    if current is not None and (
        len(current) != 2
        or not all(
            isinstance(c, MotionLaw | int | float) and not isinstance(c, bool) for c in current
        )
    ):
        raise ValueError("current: expected two motion laws or numbers (Vx, Vy)")
    if planned_energy is not None and not math.isfinite(planned_energy):
        raise ValueError(f"planned_energy: expected a finite number, got {planned_energy}")
    return x0, lam, kd_arr, hi, offset


def track(
    states: PiecewisePolynomial,
    start: Sequence[float],
    *,
    model: VehicleParams = NEROV,
    plant: VehicleParams | None = None,
    bandwidth: float | Sequence[float] = 8.5,
    kd: Sequence[float] = (1.0, 1.0, 1.0),
    dt: float = 0.014,
    reference: Reference = "smooth",
    segments: int = 14,
    limits: tuple[float | None, float | None, float | None] = (None, None, None),
    initial_offset: tuple[float, float, float] = (0.0, 0.0, 0.0),
    current: tuple[MotionLaw | float, MotionLaw | float] | None = None,
    planned_energy: float | None = None,
) -> TrackingResult:
    """Simulate the Slotine-Li controller tracking a plan.

    Parameters
    ----------
    states : the plan's states (dim 6; components 0:3 are eta_d = (x, y, psi)).
    start : the start state [x, y, psi, u, v, r] (u, v, r over ground).
    model : the controller's (nominal) vehicle model.
    plant : the simulated vehicle (default: the model itself).
    bandwidth : Lambda, a number or per-axis (3,), > 0 (the paper's 8.5).
    kd : diagonal of K_d (3,), > 0 (the paper's identity).
    dt : RK4 and hold step, s; 0 < dt <= horizon; the last step is shortened to land on T.
    reference : "smooth" (the plan's interpolant and its exact derivatives) or "ramps" (the
        paper's ``segments`` straight ramps in time, which make the inputs jump at the joins).
    segments : number of ramps, >= 1.
    limits : symmetric input limits (X, Y, Z); None for no limit.
    initial_offset : (dx, dy, dpsi) added to the start pose.
    current : earth-frame current velocity (Vx(t), Vy(t)) as motion laws or numbers.
    planned_energy : the plan's integral tau' tau dt; None to compute it from the plan as the
        model's feed-forward (inverse dynamics) along it.

    Raises
    ------
    ValueError naming the offending argument.
    """
    x0, lam, kd_arr, hi, offset = _checked_arguments(
        states, start, bandwidth, kd, dt, reference, segments, limits, initial_offset, current,
        planned_energy,
    )  # fmt: skip
    t0, tf = states.t0, states.tf
    horizon = tf - t0
    plant = model if plant is None else plant

    # time grid: fixed steps, the last shortened to land on T (a sliver below 1e-9 dt is merged)
    steps = max(1, math.ceil(horizon / dt - 1e-9))
    t = np.minimum(t0 + dt * np.arange(steps + 1), tf)
    t[-1] = tf
    h = np.diff(t)

    eta_pp = states.component(slice(0, 3))
    ref_full = _smooth_reference(eta_pp, t)
    ref = ref_full if reference == "smooth" else _ramp_reference(eta_pp, t, segments)

    # current at t, t + h/2, t + h for every step, plus a final zero-length step at T
    h_all = np.append(h, 0.0)
    cur = np.zeros((6, steps + 1))
    if current is not None:
        for k, tk in enumerate((t, t + h_all / 2, t + h_all)):
            cur[2 * k] = _law_values(current[0], tk)
            cur[2 * k + 1] = _law_values(current[1], tk)

    # plant start state: the offset pose, the water-relative velocity
    x_start = x0.copy()
    x_start[0:3] += offset
    c0, s0 = math.cos(x_start[2]), math.sin(x_start[2])
    x_start[3] -= c0 * cur[0, 0] + s0 * cur[1, 0]
    x_start[4] -= -s0 * cur[0, 0] + c0 * cur[1, 0]

    # one call: the real steps and a zero-length step at T (it yields the input at T)
    n = steps + 1
    sim = _simulator(model, plant, n)
    x_next, tau, tau_raw = sim(
        x_start,
        ref,
        cur,
        h_all[None, :],
        np.tile(lam[:, None], n),
        np.tile(kd_arr[:, None], n),
        np.tile(-hi[:, None], n),
        np.tile(hi[:, None], n),
    )
    x_rel = np.hstack([x_start[:, None], np.asarray(x_next)[:, :-1]])  # (6, n) at t
    controls = np.asarray(tau)
    demanded = np.asarray(tau_raw)

    # the states over ground: nu = nu_rel + J^T [Vx, Vy, 0]
    out = x_rel.copy()
    c, s = np.cos(out[2]), np.sin(out[2])
    out[3] += c * cur[0] + s * cur[1]
    out[4] += -s * cur[0] + c * cur[1]

    pos_err = np.hypot(out[0] - ref_full[0], out[1] - ref_full[1])
    head_err = np.abs((out[2] - ref_full[2] + np.pi) % (2 * np.pi) - np.pi)
    saturated = np.any(controls[:, :-1] != demanded[:, :-1], axis=0)
    if planned_energy is None:
        planned_energy = _feedforward_energy(eta_pp, model, lam, kd_arr)
    return TrackingResult(
        t=t,
        states=out,
        controls=controls,
        rms_position_error=float(np.sqrt(np.mean(pos_err**2))),
        max_position_error=float(np.max(pos_err)),
        final_position_error=float(pos_err[-1]),
        rms_heading_error=float(np.sqrt(np.mean(head_err**2))),
        max_heading_error=float(np.max(head_err)),
        energy_spent=float(np.sum(controls[:, :-1] ** 2 * h)),
        planned_energy=float(planned_energy),
        saturation_fraction=float(np.mean(saturated)),
        max_input_jump=float(np.max(np.abs(np.diff(controls, axis=1)))),
        reference=reference,
    )
