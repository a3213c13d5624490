"""The vehicle following its plan in closed loop: the Slotine-Li controller of the paper's
section 4 (the request's ``tracking`` block; "track" alone, in this code, is an obstacle's
sampled positions).

The controller (Fossen's book; the paper's eqs. 32-37, errata 4) is

    eta_tilde     = eta - eta_d
    eta_tilde_dot = J(psi) nu - eta_d_dot
    s             = eta_tilde_dot + Lambda eta_tilde                            (32)
    eta_r_dot     = eta_d_dot - Lambda eta_tilde                                (33)
    eta_r_ddot    = eta_d_ddot - Lambda eta_tilde_dot
    nu_r          = J^-1 eta_r_dot                                              (34)
    nu_r_dot      = J^-1 (eta_r_ddot - J_dot nu_r),  J_dot = dJ/dpsi r          (35)
    tau           = M nu_r_dot + C(nu) nu_r + D(nu) nu_r - J^T K_d s            (36)

built from the pieces of :mod:`solvers.model.vehicle`, and the plant is
:func:`solvers.model.vehicle.dynamics` of the (possibly different) plant parameters and current: the
one source of truth of the dynamics, its states over ground.

In a water current V_c(x, y, t) the controller's nominal model is the plan's: Fossen's
relative-velocity model of the request's current (:mod:`solvers.model.current`). With the current in
the body frame and its rate along the vehicle's own motion (eta_dot = J nu),

    nu_c     = J(psi)^T [Vx, Vy, 0](x, y, t),   nu_c_dot = d nu_c/d eta J nu + d nu_c/dt
    tau      = M (nu_r_dot - nu_c_dot) + C(nu - nu_c) (nu_r - nu_c)
               + D(nu - nu_c) (nu_r - nu_c) - J^T K_d s                            (36, current)

which is (36) with the velocities through the water (nu_c = 0 in still water). Subtracting
the plant's M (nu_dot - nu_c_dot) + C(nu - nu_c)(nu - nu_c) + D(nu - nu_c)(nu - nu_c) = tau
leaves M (nu - nu_r)_dot + [C + D](nu - nu_c) (nu - nu_r) = -J^T K_d s, with nu - nu_r =
J^T s: the still-water error dynamics (C skew-symmetric, D positive), so the same Lyapunov
argument holds. On the plan (zero error) tau is the plan's inverse dynamics in that current,
so a plan made in a current is tracked with the still-water plan's tiny error when the plant
meets the planned current, and a plant current that differs (``plant_current``, the request's
``tracking.current``) shows up as tracking error the feedback has to absorb. The controller
measures the velocity over ground (a DVL in bottom lock) and evaluates its current at its own
position estimate, as a vehicle carrying a current forecast would.

The closed loop is integrated with classical RK4 at a fixed step (the last step shortened to
land on the horizon); the inputs are computed at the start of each step and held over it (zero
order hold), optionally saturated. One RK4 step of the closed loop (controller, saturation and
four plant evaluations at t, t + h/2, t + h) is a single CasADi Function, folded over the whole
horizon with ``mapaccum``, so a 700-step simulation is one call into compiled CasADi code.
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
from solvers.model.current import WaterCurrent, flowing
from solvers.model.vehicle import (
    N_INPUTS,
    N_STATES,
    NEROV,
    VehicleParams,
    body_current,
    coriolis_matrix,
    damping_matrix,
    dynamics,
    field_at,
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
        velocity over ground (the plant's state, in a current too).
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
def controller(model: VehicleParams = NEROV, current: WaterCurrent | None = None) -> ca.Function:
    """The Slotine-Li control law of the nominal ``model`` in ``current`` as a CasADi Function
    (built once per model and current; None = still water).

    Returns
    -------
    Function ``controller(x[6], eta_d[3], eta_d_dot[3], eta_d_ddot[3], Lambda[3], Kd[3], t)
    -> tau[3]``; x = [eta, nu] with nu the body-frame velocity over ground, Lambda and Kd the
    diagonals of the bandwidth and gain matrices, t (s) the time the current is read at (not
    used in still water).
    """
    x = ca.SX.sym("x", N_STATES)
    eta_d = ca.SX.sym("eta_d", 3)
    eta_d_dot = ca.SX.sym("eta_d_dot", 3)
    eta_d_ddot = ca.SX.sym("eta_d_ddot", 3)
    lam = ca.SX.sym("Lambda", 3)
    kd = ca.SX.sym("Kd", 3)
    t = ca.SX.sym("t")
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
    nu_c, nu_c_dot = body_current(x, field_at(current, x, t))
    nu_water = nu - nu_c  # the vehicle's velocity through the water
    tau = (
        mass_matrix(model) @ (nu_r_dot - nu_c_dot)
        + coriolis_matrix(model, nu_water) @ (nu_r - nu_c)
        + damping_matrix(model, nu_water) @ (nu_r - nu_c)
        - J.T @ (kd * s)
    )
    return ca.Function(
        "controller",
        [x, eta_d, eta_d_dot, eta_d_ddot, lam, kd, t],
        [tau],
        ["x", "eta_d", "eta_d_dot", "eta_d_ddot", "Lambda", "Kd", "t"],
        ["tau"],
    )


@lru_cache(maxsize=32)
def closed_loop_step(
    model: VehicleParams = NEROV,
    plant: VehicleParams = NEROV,
    current: WaterCurrent | None = None,
    plant_current: WaterCurrent | None = None,
) -> ca.Function:
    """One RK4 step of the closed loop under zero-order hold, as one CasADi Function: the
    controller of ``model`` in ``current``, the plant :func:`solvers.model.vehicle.dynamics` of
    ``plant`` in ``plant_current`` (None: still water, for each).

    Returns
    -------
    Function ``step(x[6], ref[9], t, h, Lambda[3], Kd[3], lo[3], hi[3])
    -> (x_next[6], tau[3], tau_raw[3])``: x = [eta, nu] the plant state (nu over ground) at
    the step start t (s), ref = [eta_d, eta_d_dot, eta_d_ddot] there, h the step (s), lo/hi
    the input limits (+-inf for none); tau is the saturated, applied input and tau_raw the
    controller's demand.
    """
    x = ca.SX.sym("x", N_STATES)
    ref = ca.SX.sym("ref", 9)
    t = ca.SX.sym("t")
    h = ca.SX.sym("h")
    lam = ca.SX.sym("Lambda", 3)
    kd = ca.SX.sym("Kd", 3)
    lo = ca.SX.sym("lo", N_INPUTS)
    hi = ca.SX.sym("hi", N_INPUTS)
    f = dynamics(plant, plant_current)
    tau_raw = controller(model, current)(x, ref[0:3], ref[3:6], ref[6:9], lam, kd, t)
    tau = ca.fmin(ca.fmax(tau_raw, lo), hi)
    k1 = f(x, tau, t)
    k2 = f(x + h / 2 * k1, tau, t + h / 2)
    k3 = f(x + h / 2 * k2, tau, t + h / 2)
    k4 = f(x + h * k3, tau, t + h)
    x_next = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function(
        "closed_loop_step",
        [x, ref, t, h, lam, kd, lo, hi],
        [x_next, tau, tau_raw],
        ["x", "ref", "t", "h", "Lambda", "Kd", "lo", "hi"],
        ["x_next", "tau", "tau_raw"],
    )


@lru_cache(maxsize=64)
def _simulator(
    model: VehicleParams,
    plant: VehicleParams,
    current: WaterCurrent | None,
    plant_current: WaterCurrent | None,
    steps: int,
) -> ca.Function:
    """:func:`closed_loop_step` folded over ``steps`` steps (the state is accumulated)."""
    return closed_loop_step(model, plant, current, plant_current).mapaccum("closed_loop", steps)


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


def _feedforward_energy(
    eta_pp: PiecewisePolynomial,
    model: VehicleParams,
    current: WaterCurrent | None,
    lam: FloatArray,
    kd: FloatArray,
) -> float:
    """integral |tau_ff|^2 dt along the plan: the controller (of ``model`` in ``current``)
    with zero tracking error."""
    xg, wg = np.polynomial.legendre.leggauss(_GAUSS_POINTS)
    a, b = eta_pp.breaks[:-1], eta_pp.breaks[1:]
    t = (0.5 * (b - a)[:, None] * (xg[None, :] + 1) + a[:, None]).ravel()
    w = (0.5 * (b - a)[:, None] * wg[None, :]).ravel()
    ref = _smooth_reference(eta_pp, t)
    c, s = np.cos(ref[2]), np.sin(ref[2])
    nu = np.vstack([c * ref[3] + s * ref[4], -s * ref[3] + c * ref[4], ref[5]])
    n = t.size
    tau = np.asarray(
        controller(model, current).map(n)(
            np.vstack([ref[0:3], nu]),
            ref[0:3],
            ref[3:6],
            ref[6:9],
            np.tile(lam[:, None], n),
            np.tile(kd[:, None], n),
            t[None, :],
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
    currents: tuple[WaterCurrent | None, WaterCurrent | None],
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
    for name, current in zip(("current", "plant_current"), currents, strict=True):
        if current is not None and not isinstance(current, WaterCurrent):
            raise ValueError(
                f"{name}: expected a WaterCurrent (solvers.model.current.compile_current) or None, "
                f"got {type(current).__name__}"
            )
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
    current: WaterCurrent | None = None,
    plant_current: WaterCurrent | None = None,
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
    current : the water the plan was made in, the controller's nominal current; None = still
        water.
    plant_current : the water the simulated vehicle meets; None = ``current`` (as ``plant``
        defaults to ``model``); ``compile_current(0, 0)`` for still water under a controller
        that expects a current.
    planned_energy : the plan's integral tau' tau dt; None to compute it from the plan as the
        model's feed-forward (inverse dynamics in ``current``) along it.

    Raises
    ------
    ValueError naming the offending argument.
    """
    x0, lam, kd_arr, hi, offset = _checked_arguments(
        states, start, bandwidth, kd, dt, reference, segments, limits, initial_offset,
        (current, plant_current), planned_energy,
    )  # fmt: skip
    t0, tf = states.t0, states.tf
    horizon = tf - t0
    plant = model if plant is None else plant
    plant_current = current if plant_current is None else plant_current

    # time grid: fixed steps, the last shortened to land on T (a sliver below 1e-9 dt is merged)
    steps = max(1, math.ceil(horizon / dt - 1e-9))
    t = np.minimum(t0 + dt * np.arange(steps + 1), tf)
    t[-1] = tf
    h = np.diff(t)

    eta_pp = states.component(slice(0, 3))
    ref_full = _smooth_reference(eta_pp, t)
    ref = ref_full if reference == "smooth" else _ramp_reference(eta_pp, t, segments)

    # the plant starts at the offset pose, its velocity over ground as given
    x_start = x0.copy()
    x_start[0:3] += offset

    # one call: the real steps and a zero-length step at T (it yields the input at T)
    n = steps + 1
    sim = _simulator(model, plant, flowing(current), flowing(plant_current), n)
    x_next, tau, tau_raw = sim(
        x_start,
        ref,
        t[None, :],
        np.append(h, 0.0)[None, :],
        np.tile(lam[:, None], n),
        np.tile(kd_arr[:, None], n),
        np.tile(-hi[:, None], n),
        np.tile(hi[:, None], n),
    )
    out = np.hstack([x_start[:, None], np.asarray(x_next)[:, :-1]])  # (6, n) at t
    controls = np.asarray(tau)
    demanded = np.asarray(tau_raw)

    pos_err = np.hypot(out[0] - ref_full[0], out[1] - ref_full[1])
    head_err = np.abs((out[2] - ref_full[2] + np.pi) % (2 * np.pi) - np.pi)
    saturated = np.any(controls[:, :-1] != demanded[:, :-1], axis=0)
    if planned_energy is None:
        planned_energy = _feedforward_energy(eta_pp, model, flowing(current), lam, kd_arr)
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
