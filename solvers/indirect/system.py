"""The state-costate system with the obstacles' motion laws compiled in (for the ICS
integrators and the peers; the shooting functions take the centres as numbers instead, see
:mod:`solvers.indirect.shooting`), its RK4 stepper, and the control's rate."""

from __future__ import annotations

from functools import lru_cache

import casadi as ca

from solvers.indirect.options import Laws
from solvers.indirect.shooting import N_Z, costate_field, rk4_steps
from solvers.model.vehicle import N_INPUTS, VehicleParams
from solvers.motion import compile_law, t_symbol


@lru_cache(maxsize=16)
def costate_system(
    vehicle: VehicleParams, laws: Laws = ()
) -> tuple[ca.Function, ca.Function, ca.Function]:
    """The state-costate vector field and the optimal control law with the obstacles' motion
    laws compiled in (the form of :func:`solvers.indirect.shooting.costate_field` with the centres
    given as functions of t, for the ICS integrators and the peers).

    Returns
    -------
    F : Function ``F(z[12], t, b[3], w, a2[m]) -> z_dot[12]``, z = [x; lam].
    control : Function ``control(z[12], b[3]) -> tau[3]``, the Pontryagin minimiser of H.
    running : Function ``running(z[12], t, b[3], w, a2[m]) -> (tau'tau, w sum beta)``.
    """
    F_o, control, running_o = costate_field(vehicle, len(laws))
    z = ca.SX.sym("z", N_Z)
    b = ca.SX.sym("b", N_INPUTS)
    w = ca.SX.sym("w", 2)
    a2 = ca.SX.sym("a2", len(laws))
    t = t_symbol()
    o = ca.vertcat(*[e for lx, ly in laws for e in (compile_law(lx).expr, compile_law(ly).expr)])
    o = o if laws else ca.SX(0, 1)
    args, names = [z, t, b, w, a2], ["z", "t", "b", "w", "a2"]
    F = ca.Function("F", args, [F_o(z, t, b, w, a2, o)], names, ["z_dot"])
    e, p = running_o(z, t, b, w, a2, o)
    running = ca.Function("running", args, [e, p], names, ["energy", "barrier"])
    return F, control, running


@lru_cache(maxsize=16)
def rk4_stepper(vehicle: VehicleParams, laws: Laws, substeps: int) -> ca.Function:
    """Fixed-step RK4 of F with the running costs as quadratures, the laws compiled in.

    Returns
    -------
    Function ``step(z0[12], t0, dt, b[3], w, a2[m]) -> (z1[12], energy, barrier)``:
    ``substeps`` RK4 steps of dt / substeps from (t0, z0).
    """
    F, _, running = costate_system(vehicle, laws)
    z0 = ca.SX.sym("z0", N_Z)
    t0 = ca.SX.sym("t0")
    dt = ca.SX.sym("dt")
    b = ca.SX.sym("b", N_INPUTS)
    w = ca.SX.sym("w", 2)
    a2 = ca.SX.sym("a2", len(laws))
    h = dt / substeps
    starts = [t0]  # t0 + i h by repeated addition, each step's mid-point from its start
    for _ in range(substeps):
        starts.append(starts[-1] + h)
    times = [
        starts[j // 2] if j % 2 == 0 else starts[j // 2] + h / 2 for j in range(2 * substeps + 1)
    ]

    def rhs(z: ca.SX, j: int) -> tuple[ca.SX, ca.SX, ca.SX]:
        e, p = running(z, times[j], b, w, a2)
        return F(z, times[j], b, w, a2), e, p

    z, energy, barrier = rk4_steps(rhs, z0, h, substeps)
    return ca.Function(
        "rk4",
        [z0, t0, dt, b, w, a2],
        [z, energy, barrier],
        ["z0", "t0", "dt", "b", "w", "a2"],
        ["z1", "energy", "barrier"],
    )


@lru_cache(maxsize=4)
def control_rate(vehicle: VehicleParams) -> ca.Function:
    """``rate(z, z_dot, b) -> d tau / dt = (d control / dz) z_dot`` (zero on a saturated arc)."""
    _, control, _ = costate_field(vehicle, 0)
    zs = ca.SX.sym("z", N_Z)
    zd = ca.SX.sym("zd", N_Z)
    bs = ca.SX.sym("b", N_INPUTS)
    return ca.Function("rate", [zs, zd, bs], [ca.jtimes(control(zs, bs), zs, zd)])
