"""The indirect method's multiple-shooting structure, with the obstacles' positions as numbers.

The Hamiltonian's barrier (see :mod:`solvers.indirect.method`) needs an obstacle's centre only where
the right-hand side is evaluated: at the RK4 stage times t_k + i h, t_k + i h + h / 2 and
t_k + (i + 1) h of every segment. Those centres are inputs here (evaluated numerically from
the motion laws, :meth:`solvers.model.problem.Obstacle.position`), so the CasADi functions depend on
the structure only -- vehicle, number of obstacles m, segments K, RK4 substeps S, and the
kind of water current -- and are built once per structure, whatever the laws; and they can be
compiled to C once per structure (:mod:`solvers.indirect.codegen`), kept on disk across restarts. A
current uniform in space is given the same way as the centres, by its values and rates at
those times (one structure for all of them, compiled like still water's). A field that
varies in space is compiled into the dynamics (its costate equations need its gradient), so
its functions are built per field and stay on CasADi's VM: compiling each client's field
(30-70 s) would fill the cache with structures seldom used twice.

* :func:`costate_field` -- the state-costate vector field, the control law and the running
  costs, obstacle centres as inputs;
* :func:`segment_stepper` -- S RK4 steps of one segment, with the costs as quadratures;
* :func:`shooting_functions` -- the segment ends and their sensitivities mapped over the K
  segments (compiled when the library is ready);
* :class:`Shooting` -- one problem on one grid: the unknowns, the residual, the Newton step
  (sparse LU of the block-bidiagonal Jacobian), integration at any times.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from functools import lru_cache
from typing import Any, Literal

import casadi as ca
import numpy as np
from numpy.typing import NDArray
from scipy.sparse import csc_matrix
from scipy.sparse.linalg import splu

from solvers.indirect.codegen.cache import CACHE
from solvers.model.current import (
    UNIFORM,
    CurrentStructure,
    WaterCurrent,
    current_structure,
)
from solvers.model.problem import Problem
from solvers.model.vehicle import (
    N_INPUTS,
    N_STATES,
    N_UNIFORM,
    VehicleParams,
    dynamics,
    uniform_dynamics,
)
from solvers.obstacles.base import barriers, without_barrier

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]

N_Z = 2 * N_STATES
#: Stand-in for an absent bound inside the CasADi functions (avoids inf arithmetic).
UNBOUNDED = 1e30
#: The barrier: influence up to c0 (d^2 = 2 a^2), quadratic below delta.
BARRIER_C0 = 1.0
#: Part of the compiled library's key: change it when the formulas below change.
FORMULATION_VERSION = 3


def sample_rows(obstacles: int, current: CurrentStructure) -> int:
    """Rows of the per-time input ``o``: the m centres (x, y), then a uniform current's
    (Vx, Vy, dVx/dt, dVy/dt)."""
    return 2 * obstacles + (N_UNIFORM if current == UNIFORM else 0)


#: Seconds between looks for a structure's compiled library while the VM serves.
LOOK_SECONDS = 0.5


def barrier(c: ca.SX, dl: ca.SX) -> ca.SX:
    """The relaxed, truncated log barrier beta(c) of :mod:`solvers.indirect.method` (delta = dl)."""
    c0 = BARRIER_C0
    inner = -ca.log(c / c0) + c / c0 - 1
    b_dl = -ca.log(dl / c0) + dl / c0 - 1
    slope = -1 / dl + 1 / c0
    taylor = b_dl + slope * (c - dl) + 0.5 * (c - dl) ** 2 / dl**2
    return ca.if_else(c >= c0, 0, ca.if_else(c >= dl, inner, taylor))


@lru_cache(maxsize=16)
def costate_field(
    vehicle: VehicleParams, obstacles: int, current: CurrentStructure = None
) -> tuple[ca.Function, ca.Function, ca.Function]:
    """The state-costate vector field and the optimal control law, derived from dynamics()
    (in a current, the costate equations see the field's gradient through it).

    Returns
    -------
    F : ``F(z[12], t, b[3], w[2], a2[m], o[2m]) -> z_dot[12]``, z = [x; lam], t the time
        (s), w = (barrier weight, relaxation delta), o = the obstacle centres (x_1, y_1, x_2,
        ...) at that time, then a uniform current's (Vx, Vy, dVx/dt, dVy/dt) there.
    control : ``control(z[12], b[3]) -> tau[3]``, the Pontryagin minimiser of H (df/dtau =
        M^-1 does not depend on the current).
    running : ``running(z, t, b, w, a2, o) -> (tau'tau, w sum beta)``.
    """
    m = obstacles
    t = ca.SX.sym("t")
    x = ca.SX.sym("x", N_STATES)
    lam = ca.SX.sym("lam", N_STATES)
    tau = ca.SX.sym("tau", N_INPUTS)
    b = ca.SX.sym("b", N_INPUTS)
    w_delta = ca.SX.sym("w", 2)
    a2 = ca.SX.sym("a2", m)
    o = ca.SX.sym("o", sample_rows(m, current))
    penalty = ca.SX(0)
    for j in range(m):
        c = ((x[0] - o[2 * j]) ** 2 + (x[1] - o[2 * j + 1]) ** 2 - a2[j]) / a2[j]
        penalty = penalty + barrier(c, w_delta[1])
    if current == UNIFORM:
        x_dot = uniform_dynamics(vehicle)(x, tau, o[2 * m :])
    else:
        x_dot = dynamics(vehicle, current)(x, tau, t)
    hamiltonian = ca.dot(tau, tau) + w_delta[0] * penalty + ca.dot(lam, x_dot)
    lam_dot = -ca.gradient(hamiltonian, x)
    # f is affine in tau: df/dtau does not depend on tau, take it at tau = 0; nor on the
    # current, so take it in still water (a gridded field's spline call would stay in it)
    still = dynamics(vehicle)(x, tau, t)
    dfdtau = ca.substitute(ca.jacobian(still, tau), tau, ca.SX.zeros(N_INPUTS))
    tau_opt = ca.fmin(ca.fmax(-0.5 * dfdtau.T @ lam, -b), b)
    z = ca.vertcat(x, lam)
    z_dot = ca.substitute(ca.vertcat(x_dot, lam_dot), tau, tau_opt)
    args = [z, t, b, w_delta, a2, o]
    names = ["z", "t", "b", "w", "a2", "o"]
    F = ca.Function("F", args, [z_dot], names, ["z_dot"])
    control = ca.Function("control", [z, b], [tau_opt], ["z", "b"], ["tau"])
    running = ca.Function(
        "running",
        args,
        [ca.dot(tau_opt, tau_opt), w_delta[0] * penalty],
        names,
        ["energy", "barrier"],
    )
    return F, control, running


Rhs = Callable[[ca.SX, int], tuple[ca.SX, ca.SX, ca.SX]]


def rk4_steps(rhs: Rhs, z0: ca.SX, h: ca.SX, steps: int) -> tuple[ca.SX, ca.SX, ca.SX]:
    """``steps`` classical RK4 steps of length ``h`` from ``z0``, with two running costs
    integrated by the same rule: ``rhs(z, j) -> (z_dot, energy rate, barrier rate)`` at the
    j-th half step (j = 0 .. 2 steps; the caller says what time or samples that is). The one
    RK4 of the indirect method (shooting segments, and the laws-compiled stepper of
    :mod:`solvers.indirect.system`). Returns (z, energy, barrier) at the end."""
    z = z0
    energy, cost = ca.SX(0), ca.SX(0)
    for i in range(steps):
        k1, e1, p1 = rhs(z, 2 * i)
        k2, e2, p2 = rhs(z + h / 2 * k1, 2 * i + 1)
        k3, e3, p3 = rhs(z + h / 2 * k2, 2 * i + 1)
        k4, e4, p4 = rhs(z + h * k3, 2 * i + 2)
        z = z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        energy = energy + h / 6 * (e1 + 2 * e2 + 2 * e3 + e4)
        cost = cost + h / 6 * (p1 + 2 * p2 + 2 * p3 + p4)
    return z, energy, cost


@lru_cache(maxsize=16)
def segment_stepper(
    vehicle: VehicleParams, obstacles: int, substeps: int, current: CurrentStructure = None
) -> ca.Function:
    """S fixed RK4 steps of F over one segment, with the running costs as quadratures.

    Returns
    -------
    Function ``step(z0[12], t0, dt, b[3], w[2], a2[m], o[2m (2S + 1)]) -> (z1, energy,
    barrier)``: from time t0 (s), o holds the centres (and a uniform current's numbers) at
    t0 + j dt / (2 S), j = 0..2S, as the columns of a (sample_rows, 2S + 1) matrix
    (column-major).
    """
    F, _, running = costate_field(vehicle, obstacles, current)
    S, m = substeps, obstacles
    z0 = ca.SX.sym("z0", N_Z)
    t0 = ca.SX.sym("t0")
    dt = ca.SX.sym("dt")
    b = ca.SX.sym("b", N_INPUTS)
    w = ca.SX.sym("w", 2)
    a2 = ca.SX.sym("a2", m)
    rows = sample_rows(m, current)
    o = ca.SX.sym("o", rows * (2 * S + 1))
    centres = ca.reshape(o, rows, 2 * S + 1)
    h = dt / S

    def rhs(z: ca.SX, j: int) -> tuple[ca.SX, ca.SX, ca.SX]:
        t = t0 + j * (dt / (2 * S))
        e, p = running(z, t, b, w, a2, centres[:, j])
        return F(z, t, b, w, a2, centres[:, j]), e, p

    z, energy, cost = rk4_steps(rhs, z0, h, S)
    names = ["z0", "t0", "dt", "b", "w", "a2", "o"]
    return ca.Function(
        "rk4", [z0, t0, dt, b, w, a2, o], [z, energy, cost], names, ["z1", "energy", "barrier"]
    )


@dataclasses.dataclass
class ShootingFunctions:
    """The segment ends and their sensitivities over the K segments of one structure.

    ``end(Z0[12 x K], t0[1 x K], dt[1 x K], b[3 x K], w[2 x K], a2[m x K], o[2m (2S+1) x K])
    -> Z1``;
    ``jac(...) -> (Z1, Phi[12 x 12 K])``, Phi_k = dz1/dz0 of segment k, blocks side by side;
    ``step``: :func:`segment_stepper` (one segment, any dt; mapped by the caller).
    The VM versions serve until the compiled ones are ready (:meth:`current`); in a water
    current they are the only ones.
    """

    structure: dict[str, Any]
    end: ca.Function
    jac: ca.Function
    step: ca.Function
    compiled: bool = False
    build_time: float = 0.0
    _next_look: float = 0.0

    def current(self) -> tuple[ca.Function, ca.Function, ca.Function]:
        """(end, jac, step): the compiled ones once their library is ready (looked for at
        most every LOOK_SECONDS, so a Newton iteration does not pay for the look-up)."""
        if self.compilable and not self.compiled and time.monotonic() >= self._next_look:
            self._next_look = time.monotonic() + LOOK_SECONDS
            self._try_compiled(background=True)
        return self.end, self.jac, self.step

    def prepare(self) -> bool:
        """Load or build the compiled library now, waiting for the compiler (start-up, CLI)."""
        if self.compilable and not self.compiled:
            self._try_compiled(background=False)
        return self.compiled

    @property
    def compilable(self) -> bool:
        """Whether the structure is compiled to C (not a field's, see the module doc)."""
        return self.structure["current"] in (None, UNIFORM)

    def _try_compiled(self, *, background: bool) -> None:
        probe = self._probe()
        one = [a[:, :1] for a in probe]
        fns = [self.end, self.jac, self.step]
        st = self.structure
        recipe = {
            "module": __name__,
            "function": "compiled_set",
            "args": [
                st["vehicle"],
                st["obstacles"],
                st["segments"],
                st["substeps"],
                st["current"],
            ],
        }
        water = "still water" if st["current"] is None else f"current {st['current']}"
        label = (
            f"shooting: {st['obstacles']} obstacle(s), {water}, "
            f"{st['segments']} segments x {st['substeps']} substeps"
        )
        got = CACHE.lookup(st, fns, [probe, probe, one], recipe, background=background, label=label)
        if got is not None:
            self.end, self.jac, self.step = got
            self.compiled = True

    def _probe(self) -> list[FloatArray]:
        """Arguments of a check of compiled against VM values (a typical segment)."""
        K, m, S = (self.structure[k] for k in ("segments", "obstacles", "substeps"))
        z = 0.1 * np.sin(np.arange(N_Z * K, dtype=float)).reshape(N_Z, K)
        z[N_STATES:] *= 1e3
        rows = sample_rows(m, UNIFORM if self.structure["current"] == UNIFORM else None)
        o = 3.0 + np.cos(np.arange(rows * (2 * S + 1) * K, dtype=float))
        return [
            z,
            np.linspace(0.0, 5.0, K)[None, :],
            np.full((1, K), 0.25),
            np.repeat(np.array([[700.0], [UNBOUNDED], [300.0]]), K, axis=1),
            np.repeat(np.array([[1e2], [1e-3]]), K, axis=1),
            np.full((m, K), 1.0),
            o.reshape(rows * (2 * S + 1), K),
        ]


@lru_cache(maxsize=16)
def shooting_functions(
    vehicle: VehicleParams,
    obstacles: int,
    segments: int,
    substeps: int,
    current: CurrentStructure = None,
) -> ShootingFunctions:
    """The structure's :class:`ShootingFunctions` (built once; in still water compiled in the
    background)."""
    fns = _vm_functions(vehicle, obstacles, segments, substeps, current)
    fns.current()
    return fns


def _vm_functions(
    vehicle: VehicleParams,
    obstacles: int,
    segments: int,
    substeps: int,
    current: CurrentStructure = None,
) -> ShootingFunctions:
    t0 = time.perf_counter()
    step = segment_stepper(vehicle, obstacles, substeps, current)
    args = step.sx_in()
    z1 = step(*args)[0]
    end = ca.Function("shoot_end", args, [z1])
    jac = ca.Function("shoot_jac", args, [z1, ca.jacobian(z1, args[0])])
    structure = {
        "formulation": FORMULATION_VERSION,
        "vehicle": dataclasses.asdict(vehicle),
        "obstacles": obstacles,
        "segments": segments,
        "substeps": substeps,
        "current": current if not isinstance(current, WaterCurrent) else [current.x, current.y],
        "functions": ["shoot_end", "shoot_jac", "rk4"],
        "instructions": [end.n_instructions(), jac.n_instructions(), step.n_instructions()],
    }
    fns = ShootingFunctions(
        structure,
        end.map(f"shoot_end_{segments}", "serial", segments, [], []),
        jac.map(f"shoot_jac_{segments}", "serial", segments, [], []),
        step,
    )
    fns.build_time = time.perf_counter() - t0
    return fns


def compiled_set(
    vehicle: dict[str, Any],
    obstacles: int,
    segments: int,
    substeps: int,
    current: Literal["uniform"] | None = None,
) -> list[ca.Function]:
    """The VM functions a structure's library is generated from (in a child process, see
    :mod:`solvers.indirect.codegen.source`): [end, jac, step] of :func:`shooting_functions` (only
    still water's and a uniform current's are compiled, see :attr:`compilable`)."""
    params = VehicleParams(**{k: tuple(v) for k, v in vehicle.items()})
    fns = _vm_functions(params, obstacles, segments, substeps, current)
    return [fns.end, fns.jac, fns.step]


_Structure = tuple[VehicleParams, int, int, int, CurrentStructure]


def built(
    vehicle: VehicleParams,
    obstacles: int,
    segments: int,
    substeps: int,
    current: CurrentStructure = None,
) -> bool:
    """Whether the structure's functions are built in this process."""
    return (vehicle, obstacles, segments, substeps, current) in _BUILT


_BUILT: set[_Structure] = set()


class Shooting:
    """One problem on one shooting grid: unknowns, residual, Newton step, integration.

    Unknowns w = [lam(0) / s; z_1; ...; z_K-1] with z_k = [x; lam / s] at t_k = k T / K,
    shape (6 + 12 (K - 1),), s the costate scale. The residual is r = [continuity (12 (K -
    1)); x(T) - goal (6)], the costate rows of the continuity divided by s as well.

    Attributes
    ----------
    a, a2 : shape (m,), clearances and their squares (a2 may be backed off by the caller).
    b : shape (3,), input bounds, UNBOUNDED where absent.
    seg_t : shape (K + 1,), the segment boundaries.
    """

    def __init__(self, problem: Problem, segments: int, substeps: int) -> None:
        self.problem = problem
        self.K, self.substeps = segments, substeps
        circles = barriers(problem.obstacles)
        if circles is None:
            raise ValueError(
                "the indirect method has no costate term for obstacles "
                + ", ".join(repr(n) for n in without_barrier(problem.obstacles))
            )
        self.circles = circles
        self.m = len(circles)
        self.a = np.array([ob.clearance for ob in circles])
        self.a2 = self.a**2
        _, hi = problem.input_bounds()
        self.b = np.where(np.isfinite(hi), hi, UNBOUNDED)
        self.seg_t = np.linspace(0.0, problem.horizon, self.K + 1)
        self.t0 = self.seg_t[None, :-1]
        self.dt = np.full((1, self.K), problem.horizon / self.K)
        self.water = current_structure(problem.water)
        structure = (problem.vehicle, self.m, segments, substeps, self.water)
        self.functions = shooting_functions(*structure)
        _BUILT.add(structure)
        self.centres = self.obstacle_samples(self.seg_t[:-1], self.dt[0])
        self._pattern = _jacobian_pattern(self.K)

    def obstacle_samples(self, t0: FloatArray, dt: FloatArray) -> FloatArray:
        """The centres at t0 + j dt / (2S), j = 0..2S, of steps from t0 (n,) over dt (n,):
        shape (2m (2S + 1), n), the stepper's ``o`` input."""
        n, S = t0.size, self.substeps
        frac = np.arange(2 * S + 1) / (2 * S)
        times = (t0[None, :] + dt[None, :] * frac[:, None]).ravel()  # (2S + 1, n)
        rows = sample_rows(self.m, self.water)
        at = self.point_samples(times).reshape(rows, 2 * S + 1, n).transpose(1, 0, 2)
        return at.reshape((2 * S + 1) * rows, n)

    def point_samples(self, times: FloatArray) -> FloatArray:
        """The per-time input ``o`` of F at times (n,): the centres, then a uniform
        current's numbers, shape (sample_rows, n)."""
        parts = [ob.position(times) for ob in self.circles]
        if self.water == UNIFORM:
            assert self.problem.water is not None
            parts.append(self.problem.water.uniform_inputs(times))
        return np.vstack(parts) if parts else np.zeros((0, times.size))

    def _unscale(self, scale: float) -> FloatArray:
        return np.concatenate([np.ones(N_STATES), scale * np.ones(N_STATES)])

    def _fixed(self, b: FloatArray, weight: FloatArray, n: int) -> tuple[FloatArray, ...]:
        return (
            np.repeat(b[:, None], n, axis=1),
            np.repeat(weight[:, None], n, axis=1),
            np.repeat(self.a2[:, None], n, axis=1),
        )

    def scaled_starts(self, w: FloatArray) -> FloatArray:
        """Scaled z at the segment starts, shape (12, K)."""
        first = np.concatenate([self.problem.start_array, w[:N_STATES]])
        return np.hstack([first[:, None], w[N_STATES:].reshape(self.K - 1, N_Z).T])

    def residual(
        self, w: FloatArray, b: FloatArray, scale: float, weight: FloatArray
    ) -> FloatArray:
        """The scaled shooting residual, shape (12 (K - 1) + 6,)."""
        end, _, _ = self.functions.current()
        unscale = self._unscale(scale)
        zs = self.scaled_starts(w)
        ze = np.asarray(
            end(
                zs * unscale[:, None],
                self.t0,
                self.dt,
                *self._fixed(b, weight, self.K),
                self.centres,
            )
        )
        cont = ze[:, :-1] / unscale[:, None] - zs[:, 1:]
        return np.concatenate([cont.ravel(order="F"), ze[:N_STATES, -1] - self.problem.goal_array])

    def newton_step(
        self, w: FloatArray, r: FloatArray, b: FloatArray, scale: float, weight: FloatArray
    ) -> FloatArray:
        """dw solving J(w) dw = r (sparse LU of the block-bidiagonal Jacobian)."""
        _, jac, _ = self.functions.current()
        unscale = self._unscale(scale)
        zs = self.scaled_starts(w)
        fixed = self._fixed(b, weight, self.K)
        _, phi = jac(zs * unscale[:, None], self.t0, self.dt, *fixed, self.centres)
        blocks = np.asarray(phi).reshape(N_Z, self.K, N_Z).transpose(1, 0, 2)  # (K, 12, 12)
        # d r_k / d zs_k = D^-1 Phi_k D, D = diag(unscale) (the last block: its x rows only)
        blocks = blocks * (unscale[None, None, :] / unscale[None, :, None])
        rows, cols, take = self._pattern
        data = np.concatenate([blocks.reshape(-1)[take], -np.ones(N_Z * (self.K - 1))])
        n = r.size
        J = csc_matrix((data, (rows, cols)), shape=(n, n))
        return np.asarray(splu(J).solve(r))

    def pack(self, x: FloatArray, lam: FloatArray, scale: float) -> FloatArray:
        """Unknowns from states and costates at the segment starts, shape (6, K) each."""
        zs = np.vstack([x, lam / scale])
        return np.concatenate([zs[N_STATES:, 0], zs[:, 1:].T.ravel()])

    def starts(self, w: FloatArray, scale: float) -> FloatArray:
        """Unscaled z at the segment starts, shape (12, K)."""
        return self.scaled_starts(w) * self._unscale(scale)[:, None]

    def integrate(
        self, starts: FloatArray, b: FloatArray, weight: FloatArray, times: FloatArray
    ) -> FloatArray:
        """z at arbitrary times (n,) in [0, T], from the segment starts, shape (12, n)."""
        K, T = self.K, self.problem.horizon
        k = np.minimum((times / (T / K)).astype(int), K - 1)
        n = times.size
        dt = times - self.seg_t[k]
        z, _, _ = self.functions.current()[2].map(n)(
            starts[:, k],
            self.seg_t[None, k],
            dt[None, :],
            *self._fixed(b, weight, n),
            self.obstacle_samples(self.seg_t[k], dt),
        )
        return np.asarray(z)

    def costs(self, starts: FloatArray, b: FloatArray, weight: FloatArray) -> tuple[float, float]:
        """(integral tau'tau dt, barrier cost) over [0, T] from the segment starts."""
        _, e, p = self.functions.current()[2].map(self.K)(
            starts, self.t0, self.dt, *self._fixed(b, weight, self.K), self.centres
        )
        return float(np.sum(np.asarray(e))), float(np.sum(np.asarray(p)))

    def residual_norm(
        self, w: FloatArray, b: FloatArray, scale: float, weight: FloatArray
    ) -> float:
        """2-norm of the unscaled residual."""
        res = self.residual(w, b, scale, weight)
        cont = res[: N_Z * (self.K - 1)].reshape(self.K - 1, N_Z) * self._unscale(scale)
        return float(np.linalg.norm(np.concatenate([cont.ravel(), res[N_Z * (self.K - 1) :]])))


@lru_cache(maxsize=16)
def _jacobian_pattern(K: int) -> tuple[IntArray, IntArray, IntArray]:
    """Rows, columns of the Jacobian's entries (the Phi blocks' taken entries, then the -I
    of the continuity) and which entries of the (K, 12, 12) blocks are taken."""
    rows, cols, take = [], [], []
    idx = np.arange(K * N_Z * N_Z).reshape(K, N_Z, N_Z)
    for k in range(K):
        r0 = N_Z * k
        nr = N_Z if k < K - 1 else N_STATES
        first = N_STATES if k == 0 else 0  # segment 0's states are given
        c0 = 0 if k == 0 else N_STATES + N_Z * (k - 1)
        rr, cc = np.meshgrid(np.arange(nr), np.arange(first, N_Z), indexing="ij")
        rows.append(r0 + rr.ravel())
        cols.append(c0 + cc.ravel() - first)
        take.append(idx[k, :nr, first:].ravel())
    for k in range(K - 1):  # - z_k+1 in the continuity of segment k
        rows.append(N_Z * k + np.arange(N_Z))
        cols.append(N_STATES + N_Z * k + np.arange(N_Z))
    return np.concatenate(rows), np.concatenate(cols), np.concatenate(take)
