"""Peer solvers of the same planning problem, for the side-by-side figures of bench/run.py.

* :func:`opti_plan`: a hand-written CasADi ``Opti`` transcription built per request
  (Hermite-Simpson, separated form, or trapezoidal), the way a user without the service would
  write it: same objective integral tau'tau dt, same boundary states, the X bound, the obstacle
  constraint at the nodes and the interval midpoints, IPOPT, a straight-line initial guess.
  Its latency includes building the Opti problem.
* :func:`rockit_plan`: the same problem in rockit (``rockit.Ocp``), multiple shooting with RK4
  or direct collocation, IPOPT; latency includes building the Ocp. Controls are piecewise
  constant in rockit, so its discretisation is not the same as Hermite-Simpson's.
* :func:`bvp_plan`: scipy's ``solve_bvp`` on the Pontryagin boundary value problem of an
  obstacle-free problem, with the state-costate vector field from
  :func:`solvers.indirect.system.costate_system` (the peer of
  :func:`solvers.indirect.method.solve_indirect`).

Nothing here is used by the service; each function returns a :class:`PeerResult`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from solvers.model.problem import Problem
from solvers.model.vehicle import N_INPUTS, N_STATES, dynamics
from solvers.motion import t_symbol

FloatArray = NDArray[np.float64]

#: IPOPT options shared by the NLP peers (the service uses the same tolerance).
IPOPT_OPTIONS: dict[str, Any] = {"print_level": 0, "sb": "yes", "tol": 1e-8}


@dataclass
class PeerResult:
    """One peer solve.

    Attributes
    ----------
    name : which peer and discretisation.
    success : the solver reported success.
    status : the solver's own status string.
    objective : integral tau'tau dt of the peer's solution, by its own quadrature.
    build_time : seconds to build the problem (Opti/Ocp construction, Function set-up).
    solve_time : seconds in the solver.
    total_time : build + solve (the latency a user re-creating it per request sees).
    iterations : solver iterations (IPOPT) or mesh nodes (solve_bvp).
    extra : anything else worth reporting.
    """

    name: str
    success: bool
    status: str
    objective: float
    build_time: float
    solve_time: float
    total_time: float
    iterations: int = 0
    extra: dict[str, Any] = field(default_factory=dict)


def straight_line(problem: Problem, t: FloatArray) -> FloatArray:
    """States (6, n) on the straight line from start to goal at constant speed; body-frame
    velocities from the earth-frame ones with the heading interpolated linearly."""
    s = np.clip(t / problem.horizon, 0.0, 1.0)
    start, goal = problem.start_array, problem.goal_array
    pose = start[:3, None] + (goal - start)[:3, None] * s
    vel = (goal - start)[:3] / problem.horizon
    c, sn = np.cos(pose[2]), np.sin(pose[2])
    u = c * vel[0] + sn * vel[1]
    v = -sn * vel[0] + c * vel[1]
    r = np.full_like(s, vel[2])
    return np.vstack([pose, u, v, r])


# ---------------------------------------------------------------------------- CasADi Opti
def opti_plan(
    problem: Problem, nodes: int = 100, scheme: str = "hermite-simpson", expand: bool = True
) -> PeerResult:
    """Build an Opti problem for ``problem`` and solve it with IPOPT.

    Parameters
    ----------
    nodes : mesh intervals N (uniform).
    scheme : "hermite-simpson" (states and controls at nodes and midpoints, Simpson cost) or
        "trapezoidal" (states and controls at nodes, trapezoidal cost; the midpoint position
        for the obstacle constraint is the mean of the two nodes).
    expand : IPOPT on the SX-expanded problem (CasADi's advice for speed).
    """
    if scheme not in ("hermite-simpson", "trapezoidal"):
        raise ValueError(f"scheme: expected hermite-simpson or trapezoidal, got {scheme!r}")
    t0 = time.perf_counter()
    f = dynamics(problem.vehicle)
    T, n = problem.horizon, nodes
    h = T / n
    t_nodes = np.linspace(0.0, T, n + 1)
    t_mid = t_nodes[:-1] + h / 2
    opti = ca.Opti()
    X = opti.variable(N_STATES, n + 1)
    U = opti.variable(N_INPUTS, n + 1)
    F = f.map(n + 1)(X, U, 0)
    controls = [U]
    if scheme == "hermite-simpson":
        Xm = opti.variable(N_STATES, n)
        Um = opti.variable(N_INPUTS, n)
        Fm = f.map(n)(Xm, Um, 0)
        opti.subject_to(Xm == 0.5 * (X[:, :-1] + X[:, 1:]) + h / 8 * (F[:, :-1] - F[:, 1:]))
        opti.subject_to(X[:, 1:] == X[:, :-1] + h / 6 * (F[:, :-1] + 4 * Fm + F[:, 1:]))
        L, Lm = ca.sum1(U**2), ca.sum1(Um**2)
        J = h / 6 * ca.sum2(L[:, :-1] + 4 * Lm + L[:, 1:])
        mid_pos = Xm[0:2, :]
        controls.append(Um)
    else:
        opti.subject_to(X[:, 1:] == X[:, :-1] + h / 2 * (F[:, :-1] + F[:, 1:]))
        L = ca.sum1(U**2)
        J = h / 2 * ca.sum2(L[:, :-1] + L[:, 1:])
        mid_pos = 0.5 * (X[0:2, :-1] + X[0:2, 1:])
    opti.minimize(J)
    opti.subject_to(X[:, 0] == problem.start_array)
    opti.subject_to(X[:, -1] == problem.goal_array)
    for i, b in enumerate(problem.limits):
        if b is not None:
            for Uc in controls:
                opti.subject_to(opti.bounded(-b, Uc[i, :], b))
    for ob in problem.obstacles:
        a2 = ob.clearance**2
        opti.subject_to(ca.sum1((X[0:2, :] - ob.position(t_nodes)) ** 2) >= a2)
        opti.subject_to(ca.sum1((mid_pos - ob.position(t_mid)) ** 2) >= a2)
    opti.set_initial(X, straight_line(problem, t_nodes))
    if scheme == "hermite-simpson":
        opti.set_initial(Xm, straight_line(problem, t_mid))
    opti.solver("ipopt", {"expand": expand, "print_time": False}, dict(IPOPT_OPTIONS))
    t1 = time.perf_counter()
    try:
        sol = opti.solve()
        objective = float(sol.value(J))
        success = True
    except RuntimeError:
        objective = float(opti.debug.value(J))
        success = False
    t2 = time.perf_counter()
    stats = opti.stats()
    return PeerResult(
        name=f"opti-{scheme}",
        success=success,
        status=str(stats.get("return_status", "unknown")),
        objective=objective,
        build_time=t1 - t0,
        solve_time=t2 - t1,
        total_time=t2 - t0,
        iterations=int(stats.get("iter_count", 0)),
        extra={"ipopt_wall_time": float(stats.get("t_wall_total", float("nan")))},
    )


# ---------------------------------------------------------------------------- rockit
def rockit_available() -> bool:
    try:
        import rockit  # noqa: F401
    except ImportError:
        return False
    return True


def rockit_version() -> str | None:
    try:
        from importlib.metadata import version

        return version("rockit-meco")
    except Exception:
        return None


def rockit_plan(
    problem: Problem, nodes: int = 100, method: str = "multiple-shooting"
) -> PeerResult:
    """Build a rockit Ocp for ``problem`` and solve it with IPOPT.

    Parameters
    ----------
    nodes : control intervals N.
    method : "multiple-shooting" (RK4, 2 steps per interval; obstacle constraint on the
        integrator grid: the nodes and the interval midpoints) or "collocation" (Radau of
        degree 3; obstacle constraint at the nodes and the collocation points).
    Controls are piecewise constant over the intervals (rockit's default).
    """
    import rockit

    t0 = time.perf_counter()
    f = dynamics(problem.vehicle)
    T = problem.horizon
    ocp = rockit.Ocp(T=T)
    x = ocp.state(N_STATES)
    tau = ocp.control(N_INPUTS)
    ocp.set_der(x, f(x, tau, 0))
    ocp.add_objective(ocp.integral(ca.sumsqr(tau)))
    ocp.subject_to(ocp.at_t0(x) == problem.start_array)
    ocp.subject_to(ocp.at_tf(x) == problem.goal_array)
    for i, b in enumerate(problem.limits):
        if b is not None:
            ocp.subject_to(-b <= (tau[i] <= b))
    if method == "multiple-shooting":
        ocp.method(rockit.MultipleShooting(N=nodes, M=2, intg="rk"))
        grid = "integrator"
    elif method == "collocation":
        ocp.method(rockit.DirectCollocation(N=nodes, M=1, degree=3))
        grid = "integrator_roots"
    else:
        raise ValueError(f"method: expected multiple-shooting or collocation, got {method!r}")
    ts = t_symbol()
    for ob in problem.obstacles:
        centre = ca.Function("centre", [ts], [ca.vertcat(ob.x.expr, ob.y.expr)])
        ocp.subject_to(ca.sumsqr(x[0:2] - centre(ocp.t)) >= ob.clearance**2, grid=grid)
    start, goal = problem.start_array, problem.goal_array
    line = straight_line(problem, np.array([0.0]))[:, 0]  # constant velocities of the line
    pose = ca.DM(start[:3]) + ca.DM(goal[:3] - start[:3]) * ocp.t / T
    ocp.set_initial(x, ca.vertcat(pose, ca.DM(line[3:]) + 0 * ocp.t))
    ocp.solver("ipopt", {"expand": True, "print_time": False, "ipopt": dict(IPOPT_OPTIONS)})
    t1 = time.perf_counter()
    try:
        sol = ocp.solve()
        success = True
    except Exception:
        sol = ocp.non_converged_solution
        success = False
    t2 = time.perf_counter()
    # piecewise constant controls: the objective is exact as a sum over the control grid
    tt, taus = sol.sample(tau, grid="control")
    taus = np.asarray(taus).reshape(-1, N_INPUTS)
    objective = float(np.sum(np.diff(np.asarray(tt).ravel()) * np.sum(taus[:-1] ** 2, axis=1)))
    stats = ocp._method.opti.stats()
    return PeerResult(
        name=f"rockit-{method}",
        success=success,
        status=str(stats.get("return_status", "unknown")),
        objective=objective,
        build_time=t1 - t0,
        solve_time=t2 - t1,
        total_time=t2 - t0,
        iterations=int(stats.get("iter_count", 0)),
    )


# ---------------------------------------------------------------------------- solve_bvp
def bvp_plan(
    problem: Problem,
    guess_t: FloatArray | None = None,
    guess_z: FloatArray | None = None,
    scale: float = 1e5,
    tol: float = 1e-8,
) -> PeerResult:
    """scipy's ``solve_bvp`` on the necessary conditions of an obstacle-free problem.

    The unknowns are z = [x; lam / scale]; F and its Jacobian come from CasADi
    (:func:`solvers.indirect.system.costate_system`), the controls from its Pontryagin minimiser.

    Parameters
    ----------
    guess_t, guess_z : initial mesh (n,) and guess (12, n) in the original variables; None for
        a cold start (straight line, zero costates, 101 nodes).
    """
    from scipy.integrate import simpson, solve_bvp

    from solvers.indirect.shooting import UNBOUNDED
    from solvers.indirect.system import costate_system

    if problem.obstacles:
        raise ValueError("bvp_plan handles obstacle-free problems only")
    t0 = time.perf_counter()
    F, control, _ = costate_system(problem.vehicle)
    _, hi = problem.input_bounds()
    b = np.where(np.isfinite(hi), hi, UNBOUNDED)
    z_sym = ca.SX.sym("z", 2 * N_STATES)
    unscale = np.concatenate([np.ones(N_STATES), scale * np.ones(N_STATES)])
    S = ca.DM(unscale)
    rhs_s = F(z_sym * S, 0.0, b, ca.DM([0.0, 1.0]), ca.DM.zeros(0, 1)) / S
    G = ca.Function("G", [z_sym], [rhs_s, ca.jacobian(rhs_s, z_sym)])

    def rhs(t: FloatArray, z: FloatArray) -> FloatArray:
        return np.asarray(G.map(z.shape[1])(z)[0])

    def jac(t: FloatArray, z: FloatArray) -> FloatArray:
        n = z.shape[1]
        J = np.asarray(G.map(n)(z)[1])  # (12, 12 n), blocks side by side
        return J.reshape(2 * N_STATES, n, 2 * N_STATES).transpose(0, 2, 1)

    def bc(za: FloatArray, zb: FloatArray) -> FloatArray:
        return np.concatenate(
            [za[:N_STATES] - problem.start_array, zb[:N_STATES] - problem.goal_array]
        )

    if guess_t is None or guess_z is None:
        t_mesh = np.linspace(0.0, problem.horizon, 101)
        z0 = np.vstack([straight_line(problem, t_mesh), np.zeros((N_STATES, t_mesh.size))])
        label = "cold"
    else:
        t_mesh = guess_t
        z0 = guess_z / unscale[:, None]
        label = "warm"
    t1 = time.perf_counter()
    sol = solve_bvp(rhs, bc, t_mesh, z0, fun_jac=jac, tol=tol, max_nodes=20000)
    t2 = time.perf_counter()
    tq = np.linspace(0.0, problem.horizon, 4001)
    z = np.asarray(sol.sol(tq)) * unscale[:, None]
    taus = np.asarray(control.map(tq.size)(z, np.tile(b[:, None], (1, tq.size))))
    objective = float(simpson(np.sum(taus**2, axis=0), x=tq))
    return PeerResult(
        name=f"solve_bvp-{label}",
        success=bool(sol.success),
        status=str(sol.message),
        objective=objective,
        build_time=t1 - t0,
        solve_time=t2 - t1,
        total_time=t2 - t0,
        iterations=int(sol.x.size),
        extra={"max_rms_residual": float(np.max(sol.rms_residuals))},
    )
