"""Direct collocation of the planning problem: Hermite-Simpson and Legendre-Gauss-Radau.

The NLP is built once per *structure* (vehicle, number of obstacles, number of mesh intervals,
scheme) and cached; everything else is data passed at solve time:

* the mesh interval lengths h_k (so the horizon and a refined, non-uniform mesh need no
  rebuild) and the obstacle centres at every constraint point are NLP parameters; in a
  water current uniform in space its values and rates at the points where the dynamics are
  evaluated are parameters too (one NLP for every uniform current), and a field that varies
  in space is part of the structure (compiled into the dynamics), with those points' times
  as parameters;
* the boundary states and the actuator limits are variable bounds (lbx/ubx);
* the clearances a^2 are constraint bounds (lbg).

Hermite-Simpson (separated form; Betts, "Practical Methods for Optimal Control", sec. 4.6.6):
states X_k at the nodes and X_m at the midpoints, controls at both; defects

    X_m = (X_k + X_k+1) / 2 + h/8 (f_k - f_k+1),   X_k+1 - X_k = h/6 (f_k + 4 f_m + f_k+1),

cost by Simpson's rule; the interpolant is the cubic Hermite state and the quadratic control.

Legendre-Gauss-Radau of degree d (3 by default): per interval, the state is the degree-d
polynomial through the interval start and the d Radau points (the last one is the interval
end); its derivative equals h f at the Radau points; the cost uses the Radau quadrature
(exact to degree 2d - 2); controls live at the Radau points, interpolated by degree d - 1.

Obstacle constraints (x - x_obs)^2 + (y - y_obs)^2 >= a^2 hold at every node and collocation
point; between them the certificate checks them in continuous time
(:mod:`solvers.certify.assessment`).

Actuator limits hold on the whole control interpolant, not only at the points: each interval's
control is a quadratic, and by the convex-hull property of its Bernstein form it stays within
[-b, b] when its three Bernstein coefficients do. Those are linear in the control values, so
they are linear constraint rows, for the inputs the structure marks as limited (the limits
themselves are bounds). Hermite-Simpson: the end coefficients are the node
controls (variable bounds), the middle one B1 = 2 u_m - (u_k + u_k+1) / 2 is a row. Radau: the
quadratic through the 3 Radau points is extrapolated to the interval start, so B0 = p(0) and
B1 = p(0) + p'(0) / 2 are rows (B2 is the control at the interval end).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache
from typing import Literal

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from solvers.interpolant import PiecewisePolynomial, Trajectory, lagrange_to_monomial
from solvers.model.current import UNIFORM, CurrentStructure, current_structure
from solvers.model.problem import Problem
from solvers.model.vehicle import (
    N_INPUTS,
    N_STATES,
    N_UNIFORM,
    VehicleParams,
    dynamics,
    uniform_dynamics,
)
from solvers.obstacles.base import KeepOutShape

FloatArray = NDArray[np.float64]
Scheme = Literal["hermite-simpson", "radau"]
#: The obstacles' part of one solve's data: parameters, rows' lower and upper bounds.
KeepOutData = tuple[FloatArray, FloatArray, FloatArray]
SCHEMES: tuple[Scheme, ...] = ("hermite-simpson", "radau")
RADAU_DEGREE = 3
#: The control bounds and the Bernstein rows are held this fraction inside the limits: IPOPT
#: relaxes every bound by its bound_relax_factor (1e-8, relative) and (since 3.14) does not
#: project the solution back, so a control at the limit itself ends up to 1e-8 beyond it.
LIMIT_MARGIN = 5e-8


@dataclass(frozen=True)
class StructureKey:
    """What fixes the shape of the NLP; everything else is a parameter or a bound.

    ``limited`` says which inputs (X, Y, Z) have Bernstein-coefficient rows; the limits
    themselves are bounds. Rows for an unbounded input, even with infinite bounds, change
    IPOPT's path (case 2, without limits, ended in another local optimum), so an NLP without
    limits has none.
    """

    vehicle: VehicleParams
    obstacles: tuple[KeepOutShape, ...]
    intervals: int
    scheme: Scheme
    limited: tuple[bool, bool, bool] = (False, False, False)
    current: CurrentStructure = None
    course_keeping: bool = False

    @property
    def n_obstacles(self) -> int:
        return len(self.obstacles)

    @classmethod
    def of(cls, problem: Problem, intervals: int, scheme: Scheme) -> StructureKey:
        """The structure of ``problem`` on a mesh of ``intervals`` intervals."""
        bx, by, bz = problem.limits
        limited = (bx is not None, by is not None, bz is not None)
        return cls(
            problem.vehicle,
            tuple(ob.shape for ob in problem.obstacles),
            intervals,
            scheme,
            limited,
            current_structure(problem.water),
            problem.course_keeping is not None,
        )


class Transcription:
    """The NLP of one structure, with the maps between problem data and NLP vectors.

    Built by :func:`transcription`, which caches it per :class:`StructureKey`.
    """

    def __init__(self, key: StructureKey) -> None:
        self.key = key
        n = key.intervals
        if n < 2:
            raise ValueError(f"intervals: expected >= 2, got {n}")
        if key.current == UNIFORM:
            self.f = uniform_dynamics(key.vehicle)
        else:
            self.f = dynamics(key.vehicle, key.current)
        self._limited = [i for i, on in enumerate(key.limited) if on]
        self.param_slices: list[slice] = []  # each obstacle's, in p after the intervals' h
        self.row_slices: list[slice] = []  # each obstacle's, in the keep-out rows
        self.variable_slices: list[slice] = []  # each obstacle's, in its own variables (K)
        if key.scheme == "hermite-simpson":
            self._build_hermite_simpson(n)
        elif key.scheme == "radau":
            self._build_radau(n, RADAU_DEGREE)
        else:
            raise ValueError(f"scheme: expected one of {SCHEMES}, got {key.scheme!r}")
        self.n_w = int(self.w.shape[0])
        self.n_g = int(self.g.shape[0])
        self.n_p = int(self.p.shape[0])
        self.nlp = {"x": self.w, "p": self.p, "f": self.J, "g": self.g}

    # ------------------------------------------------------------------ building
    def _obstacle_constraints(self, pos: ca.SX) -> tuple[ca.SX, ca.SX]:
        """Every obstacle's parameters and rows (:meth:`KeepOutShape.rows`), stacked in the
        obstacles' order; records each one's slices of p (after the interval lengths) and of
        the keep-out rows."""
        params, rows, variables = [], [], []
        i_p = i_g = i_v = 0
        for shape in self.key.obstacles:
            part = shape.rows(pos)
            n_p, n_g, n_v = (int(x.numel()) for x in (part.parameters, part.rows, part.variables))
            params.append(part.parameters)
            rows.append(part.rows)
            variables.append(part.variables)
            self.param_slices.append(slice(i_p, i_p + n_p))
            self.row_slices.append(slice(i_g, i_g + n_g))
            self.variable_slices.append(slice(i_v, i_v + n_v))
            i_p, i_g, i_v = i_p + n_p, i_g + n_g, i_v + n_v
        self.n_keep_out = i_g
        self.keep_out_variables = ca.vertcat(*variables) if variables else ca.SX(0, 1)
        if not rows:
            return ca.SX(0, 1), ca.SX(0, 1)
        return ca.vertcat(*params), ca.vertcat(*rows)

    def _course_deviation(self, pos: ca.SX) -> ca.SX | None:
        """With course keeping: weight * active * |pos - ref|^2 at the state points (1,
        n_points), from parameters (the reference ref (2, n_points), the windows' 0/1 per
        point, the weight) kept in ``_course_parameters``; None without."""
        self._course_parameters = ca.SX(0, 1)
        if not self.key.course_keeping:
            return None
        n_pts = int(pos.shape[1])
        ref = ca.SX.sym("course", 2, n_pts)
        on = ca.SX.sym("course_on", 1, n_pts)
        weight = ca.SX.sym("course_weight")
        self._course_parameters = ca.vertcat(ca.vec(ref), ca.vec(on), weight)
        return weight * on * ca.sum1((pos - ref) ** 2)

    def _input_symbols(self, n_pts: int) -> ca.SX:
        """The third input of f at the n_pts points the dynamics are evaluated at: zeros in
        still water (f does not use t), the times (1, n_pts) in a field, the current's values
        and rates (4, n_pts) in a uniform current; parameters in a current."""
        if self.key.current is None:
            return ca.SX.zeros(1, n_pts)
        rows = N_UNIFORM if self.key.current == UNIFORM else 1
        return ca.SX.sym("cp", rows, n_pts)

    def _input_parameters(self, inputs: ca.SX) -> ca.SX:
        return ca.vec(inputs) if self.key.current is not None else ca.SX(0, 1)

    def _point_inputs(self, problem: Problem, times: FloatArray) -> FloatArray:
        """Values of :meth:`_input_symbols` at the given times (n,)."""
        if self.key.current is None:
            return np.zeros((1, times.size))
        if self.key.current == UNIFORM:
            assert problem.water is not None
            return problem.water.uniform_inputs(times)
        return times[None, :]

    def _build_hermite_simpson(self, n: int) -> None:
        X = ca.SX.sym("X", N_STATES, n + 1)
        U = ca.SX.sym("U", N_INPUTS, n + 1)
        Xm = ca.SX.sym("Xm", N_STATES, n)
        Um = ca.SX.sym("Um", N_INPUTS, n)
        h = ca.SX.sym("h", 1, n)
        inputs = self._input_symbols(2 * n + 1)  # nodes, then midpoints (point_times' order)
        self._f_nodes, self._f_mids = self.f.map(n + 1), self.f.map(n)  # reused in trajectory()
        F = self._f_nodes(X, U, inputs[:, : n + 1])
        Fm = self._f_mids(Xm, Um, inputs[:, n + 1 :])
        H = ca.repmat(h, N_STATES, 1)
        g_mid = Xm - 0.5 * (X[:, :n] + X[:, 1:]) - H / 8 * (F[:, :n] - F[:, 1:])
        g_def = X[:, 1:] - X[:, :n] - H / 6 * (F[:, :n] + 4 * Fm + F[:, 1:])
        L = ca.sum1(U**2)
        Lm = ca.sum1(Um**2)
        self.J = ca.sum2(h / 6 * (L[:, :n] + 4 * Lm + L[:, 1:]))
        self.n_points = 2 * n + 1
        pos = ca.horzcat(X[0:2, :], Xm[0:2, :])
        D = self._course_deviation(pos)  # nodes, then midpoints
        if D is not None:
            self.J += ca.sum2(h / 6 * (D[:, :n] + 4 * D[:, n + 1 :] + D[:, 1 : n + 1]))
        p_obs, g_obs = self._obstacle_constraints(pos)
        self.n_dyn = int(g_mid.numel() + g_def.numel())
        rows = self._limited
        g_lim = 2 * Um[rows, :] - 0.5 * (U[rows, :n] + U[rows, 1:])  # middle Bernstein coeffs
        self.n_limit_rows = n
        self.g = ca.vertcat(ca.vec(g_mid), ca.vec(g_def), g_obs, ca.vec(g_lim))
        self.w = ca.vertcat(ca.vec(X), ca.vec(U), ca.vec(Xm), ca.vec(Um), self.keep_out_variables)
        self.p = ca.vertcat(
            ca.vec(h), p_obs, self._input_parameters(inputs), self._course_parameters
        )
        self._sizes = {
            "X": (N_STATES, n + 1),
            "U": (N_INPUTS, n + 1),
            "Xm": (N_STATES, n),
            "Um": (N_INPUTS, n),
        }
        self._add_keep_out_block()

    def _build_radau(self, n: int, d: int) -> None:
        tau = np.array([0.0, *ca.collocation_points(d, "radau")])
        self.tau = tau
        A = lagrange_to_monomial(tau)  # values (.., d+1) @ A -> monomial coeffs
        # derivative matrix: D[i, j] = l_i'(tau_j) for j = 1..d
        deriv = np.zeros((d + 1, d))
        for i in range(d + 1):
            poly = np.polynomial.Polynomial(A[i])
            deriv[i] = poly.deriv()(tau[1:])
        B = lagrange_to_monomial(tau[1:])
        weights = np.array([np.polynomial.Polynomial(B[j]).integ()(1.0) for j in range(d)])
        self.quad_weights = weights
        Z = ca.SX.sym("Z", N_STATES, d * n + 1)
        U = ca.SX.sym("U", N_INPUTS, d * n)
        h = ca.SX.sym("h", 1, n)
        inputs = self._input_symbols(d * n)  # the collocation points (point_times without 0)
        F = self.f.map(d * n)(Z[:, 1:], U, inputs)
        Dm = ca.DM(deriv)
        defects = []
        for k in range(n):
            zk = Z[:, d * k : d * k + d + 1]
            defects.append(zk @ Dm - h[k] * F[:, d * k : d * k + d])
        g_def = ca.horzcat(*defects)
        L = ca.reshape(ca.sum1(U**2), d, n)  # column k: the d points of interval k
        self.J = ca.sum2(h * (ca.DM(weights).T @ L))
        self.n_points = d * n + 1
        D = self._course_deviation(Z[0:2, :])  # the start, then the collocation points
        if D is not None:
            self.J += ca.sum2(h * (ca.DM(weights).T @ ca.reshape(D[:, 1:], d, n)))
        p_obs, g_obs = self._obstacle_constraints(Z[0:2, :])
        self.n_dyn = int(g_def.numel())
        # Bernstein coefficients B0 = a0, B1 = a0 + a1 / 2 of the control quadratic (monomial
        # coefficients a = values @ Ac); B2 is the control at the interval end
        Ac = lagrange_to_monomial(tau[1:])
        to_bernstein = ca.DM(Ac @ np.array([[1.0, 1.0], [0.0, 0.5], [0.0, 0.0]]))
        rows = self._limited
        g_lim = ca.horzcat(*[U[rows, d * k : d * k + d] @ to_bernstein for k in range(n)])
        self.n_limit_rows = 2 * n
        self.g = ca.vertcat(ca.vec(g_def), g_obs, ca.vec(g_lim))
        self.w = ca.vertcat(ca.vec(Z), ca.vec(U), self.keep_out_variables)
        self.p = ca.vertcat(
            ca.vec(h), p_obs, self._input_parameters(inputs), self._course_parameters
        )
        self._sizes = {"Z": (N_STATES, d * n + 1), "U": (N_INPUTS, d * n)}
        self._add_keep_out_block()

    def _add_keep_out_block(self) -> None:
        """The obstacles' own variables, last in w (block "K", unbounded), if any."""
        n_k = int(self.keep_out_variables.numel())
        if n_k:
            self._sizes["K"] = (n_k, 1)

    # ------------------------------------------------------------------ data maps
    def _split(self, w: FloatArray) -> dict[str, FloatArray]:
        out: dict[str, FloatArray] = {}
        i = 0
        for name, (r, c) in self._sizes.items():
            out[name] = np.asarray(w[i : i + r * c]).reshape((c, r)).T
            i += r * c
        return out

    def _join(self, parts: dict[str, FloatArray]) -> FloatArray:
        return np.concatenate([parts[name].T.ravel() for name in self._sizes])

    def point_times(self, breaks: FloatArray) -> FloatArray:
        """Times of the state points in the order the obstacle constraints use, (n_points,)."""
        h = np.diff(breaks)
        if self.key.scheme == "hermite-simpson":
            return np.concatenate([breaks, breaks[:-1] + h / 2])
        d = RADAU_DEGREE
        inner = (breaks[:-1, None] + h[:, None] * self.tau[None, 1:]).ravel()
        return np.concatenate([[breaks[0]], inner]) if d else breaks

    def control_times(self, breaks: FloatArray) -> FloatArray:
        """Times of the control variables, in their storage order."""
        h = np.diff(breaks)
        if self.key.scheme == "hermite-simpson":
            return np.concatenate([breaks, breaks[:-1] + h / 2])
        return (breaks[:-1, None] + h[:, None] * self.tau[None, 1:]).ravel()

    def keep_outs(
        self,
        problem: Problem,
        breaks: FloatArray,
        margins: FloatArray | None = None,
        swept: tuple[bool, ...] = (),
    ) -> KeepOutData:
        """Every obstacle's :meth:`~solvers.obstacles.base.Obstacle.keep_out` at the
        constraint points of ``breaks``, stacked: its parameters (the obstacles' part of p,
        in the slices ``param_slices`` give) and its rows' lower and upper bounds. ``margins``
        (m, per obstacle; zeros by default) grow the clearances; the obstacles flagged in
        ``swept`` are kept out of what they sweep where they are fast."""
        times = self.point_times(breaks)
        parts = [
            ob.keep_out(
                times,
                problem.horizon,
                0.0 if margins is None else float(margins[j]),
                j < len(swept) and swept[j],
            )
            for j, ob in enumerate(problem.obstacles)
        ]
        if not parts:
            return np.zeros(0), np.zeros(0), np.zeros(0)
        return (
            np.concatenate([k.parameters for k in parts]),
            np.concatenate([k.lower for k in parts]),
            np.concatenate([k.upper for k in parts]),
        )

    def parameters(
        self, problem: Problem, breaks: FloatArray, keep: KeepOutData | None = None
    ) -> FloatArray:
        """NLP parameter vector: interval lengths, the obstacles' parameters (``keep``, their
        :meth:`keep_outs`, by default without margins), then (in a current) the times of the
        dynamics' points, then (with course keeping) the course at the state points, where it
        applies and its weight."""
        times = self.point_times(breaks)
        keep = self.keep_outs(problem, breaks) if keep is None else keep
        parts = [np.diff(breaks), keep[0]]
        if self.key.current is not None:
            at = times if self.key.scheme == "hermite-simpson" else times[1:]
            parts.append(self._point_inputs(problem, at).T.ravel())
        course = problem.course_keeping
        if self.key.course_keeping:
            assert course is not None, "a course-keeping NLP needs the problem's course"
            parts += [
                course.reference(times).T.ravel(),
                course.active(times),
                np.array([course.weight]),
            ]
        return np.concatenate(parts)

    def bounds(
        self,
        problem: Problem,
        breaks: FloatArray | None = None,
        keep: KeepOutData | None = None,
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """lbx, ubx, lbg, ubg: boundary states and actuator limits (at the control points), then
        the rows: defects, keep-outs, and the limits on the controls' Bernstein coefficients.

        The rows are ordered [defects (n_dyn), keep-outs (n_keep_out: each obstacle's rows,
        ``keep``, by default :meth:`keep_outs` on ``breaks`` or the uniform mesh), limits (one
        per limited input and Bernstein coefficient: n_limited * n_limit_rows)]."""
        lo_u, hi_u = problem.input_bounds()
        lo_u, hi_u = lo_u * (1 - LIMIT_MARGIN), hi_u * (1 - LIMIT_MARGIN)
        missing = [
            name
            for name, b, on in zip("XYZ", hi_u, self.key.limited, strict=True)
            if np.isfinite(b) and not on
        ]
        if missing:
            raise ValueError(
                f"limits: the NLP structure has no limit rows for {', '.join(missing)}; "
                "build its key with StructureKey.of(problem, ...)"
            )
        rows = self._limited
        inf = np.inf
        lo: dict[str, FloatArray] = {}
        hi: dict[str, FloatArray] = {}
        for name, (r, c) in self._sizes.items():
            if name.startswith("U"):
                lo[name] = np.repeat(lo_u[:, None], c, axis=1)
                hi[name] = np.repeat(hi_u[:, None], c, axis=1)
            else:
                lo[name] = np.full((r, c), -inf)
                hi[name] = np.full((r, c), inf)
        first = "X" if "X" in self._sizes else "Z"
        for arr in (lo, hi):
            arr[first][:, 0] = problem.start
            arr[first][:, -1] = problem.goal
        if keep is None:
            if breaks is None:
                breaks = np.linspace(0.0, problem.horizon, self.key.intervals + 1)
            keep = self.keep_outs(problem, breaks)
        _, lo_k, hi_k = keep
        lbg = np.concatenate([np.zeros(self.n_dyn), lo_k, np.tile(lo_u[rows], self.n_limit_rows)])
        ubg = np.concatenate([np.zeros(self.n_dyn), hi_k, np.tile(hi_u[rows], self.n_limit_rows)])
        return self._join(lo), self._join(hi), lbg, ubg

    def initial_guess(
        self,
        breaks: FloatArray,
        states: Callable[[FloatArray], FloatArray],
        controls: Callable[[FloatArray], FloatArray],
        problem: Problem | None = None,
    ) -> FloatArray:
        """NLP start vector from callables t (n,) -> states (6, n) and controls (3, n); the
        obstacles' own variables from ``problem``'s obstacles on those states
        (:meth:`~solvers.obstacles.base.Obstacle.keep_out_start`), zeros without it."""
        pts = self.point_times(breaks)
        ctl = self.control_times(breaks)
        xs = states(pts)
        us = controls(ctl)
        parts: dict[str, FloatArray]
        if self.key.scheme == "hermite-simpson":
            n1 = breaks.size
            parts = {"X": xs[:, :n1], "U": us[:, :n1], "Xm": xs[:, n1:], "Um": us[:, n1:]}
        else:
            parts = {"Z": xs, "U": us}
        if "K" in self._sizes:
            k = np.zeros(self._sizes["K"][0])
            if problem is not None:
                for ob, sl in zip(problem.obstacles, self.variable_slices, strict=True):
                    k[sl] = ob.keep_out_start(pts, xs[:2])
            parts["K"] = k[:, None]
        return self._join(parts)

    def shift_states(
        self, w: FloatArray, breaks: FloatArray, delta: Callable[[FloatArray], FloatArray]
    ) -> FloatArray:
        """A copy of the NLP vector ``w`` with delta(t) (6, n) added to the state at every
        state point (to move a previous solution onto new boundary states)."""
        parts = self._split(w)
        pts = self.point_times(breaks)
        d = delta(pts)
        if self.key.scheme == "hermite-simpson":
            n1 = breaks.size
            parts["X"] = parts["X"] + d[:, :n1]
            parts["Xm"] = parts["Xm"] + d[:, n1:]
        else:
            parts["Z"] = parts["Z"] + d
        return self._join(parts)

    def trajectory(self, w: FloatArray, breaks: FloatArray, problem: Problem) -> Trajectory:
        """Read an NLP solution of ``problem`` back as the scheme's interpolant."""
        parts = self._split(w)
        h = np.diff(breaks)
        n = h.size
        if self.key.scheme == "hermite-simpson":
            X, U, Xm, Um = parts["X"], parts["U"], parts["Xm"], parts["Um"]
            F = np.asarray(self._f_nodes(X, U, self._point_inputs(problem, breaks)))
            mids = self._point_inputs(problem, breaks[:-1] + h / 2)
            Fm = np.asarray(self._f_mids(Xm, Um, mids))
            fk, fk1, x0 = F[:, :n], F[:, 1:], X[:, :n]
            sc = np.zeros((n, N_STATES, 4))
            sc[:, :, 0] = x0.T
            sc[:, :, 1] = (h * fk).T
            sc[:, :, 2] = (h / 2 * (-3 * fk + 4 * Fm - fk1)).T
            sc[:, :, 3] = (h / 3 * (2 * fk - 4 * Fm + 2 * fk1)).T
            uk, uk1 = U[:, :n], U[:, 1:]
            cc = np.zeros((n, N_INPUTS, 3))
            cc[:, :, 0] = uk.T
            cc[:, :, 1] = (-3 * uk + 4 * Um - uk1).T
            cc[:, :, 2] = (2 * uk - 4 * Um + 2 * uk1).T
            L = np.sum(U**2, axis=0)
            Lm = np.sum(Um**2, axis=0)
            objective = float(np.sum(h / 6 * (L[:n] + 4 * Lm + L[1:])))
        else:
            d = RADAU_DEGREE
            Z, U = parts["Z"], parts["U"]
            A = lagrange_to_monomial(self.tau)
            Ac = lagrange_to_monomial(self.tau[1:])
            sc = np.stack([Z[:, d * k : d * k + d + 1] @ A for k in range(n)])
            cc = np.stack([U[:, d * k : d * k + d] @ Ac for k in range(n)])
            L = np.sum(U**2, axis=0).reshape(n, d)
            objective = float(np.sum(h * (L @ self.quad_weights)))
        return Trajectory(
            PiecewisePolynomial(breaks.copy(), sc),
            PiecewisePolynomial(breaks.copy(), cc),
            objective,
        )

    def defect_costates(
        self, lam_g: FloatArray, breaks: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """Costate estimates from IPOPT's multipliers of the defect constraints.

        With IPOPT's Lagrangian J + lam_g' g, stationarity in a control at a collocation point
        compared with Pontryagin's tau = -(1/2) (df/dtau)' lam gives

        * Hermite-Simpson (the midpoint control enters J with weight 4 h / 6 and the defect
          X_k+1 - X_k - h/6 (f_k + 4 f_m + f_k+1) with -4 h / 6): lam(t_k + h/2) = -lam_def_k;
        * Radau (J with weight h w_j, the defect sum_i Z_i D_ij - h f_j with -h):
          lam(t_k + h tau_j) = -lam_kj / w_j.

        Returns
        -------
        times : shape (n,), increasing; costates : shape (6, n).
        """
        n = breaks.size - 1
        h = np.diff(breaks)
        if self.key.scheme == "hermite-simpson":
            n6 = N_STATES * n
            lam_def = np.asarray(lam_g[n6 : 2 * n6]).reshape(n, N_STATES).T
            return breaks[:-1] + h / 2, -lam_def
        d = RADAU_DEGREE
        lam = np.asarray(lam_g[: N_STATES * d * n]).reshape(d * n, N_STATES).T  # (6, d n)
        weights = np.tile(self.quad_weights, n)
        times = (breaks[:-1, None] + h[:, None] * self.tau[None, 1:]).ravel()
        return times, -lam / weights[None, :]

    def lift_multipliers(
        self,
        coarse: Transcription,
        coarse_breaks: FloatArray,
        breaks: FloatArray,
        lam_x: FloatArray,
        lam_g: FloatArray,
    ) -> tuple[FloatArray, FloatArray] | None:
        """Multipliers (lam_x (n_w,), lam_g (n_g,)) of this NLP on ``breaks`` interpolated in
        time from a solution (lam_x, lam_g) of ``coarse`` on ``coarse_breaks``: a dual start
        for the full mesh from the screening mesh. Hermite-Simpson only (None otherwise).

        The defect multipliers are costates (:meth:`defect_costates`) and carry over as they
        are; a pointwise constraint's multiplier (midpoint defects, keep-outs of one row per
        point, Bernstein rows, control bounds) scales with the interval length, so it is
        multiplied by h / h_coarse.
        """
        if self.key.scheme != "hermite-simpson" or coarse.key.scheme != "hermite-simpson":
            return None
        nc, nf = coarse.key.intervals, self.key.intervals
        m, nl = coarse.key.n_obstacles, len(coarse._limited)
        if (coarse.key.obstacles, nl) != (self.key.obstacles, len(self._limited)):
            return None
        if not all(shape.pointwise for shape in self.key.obstacles):
            return None  # rows not one per point: nothing to interpolate in time
        tc, tf = coarse_breaks, breaks
        mc, mf = (tc[:-1] + tc[1:]) / 2, (tf[:-1] + tf[1:]) / 2
        r = np.interp(mf, mc, np.diff(tc)) ** -1 * np.diff(tf)  # h / h_coarse per interval
        r_pts = np.concatenate(
            [np.interp(tf, mc, 1 / np.diff(tc)) * np.interp(tf, mf, np.diff(tf)), r]
        )

        def at(vals: FloatArray, src: FloatArray, dst: FloatArray) -> FloatArray:
            return np.vstack([np.interp(dst, src, v) for v in vals])

        n6 = N_STATES * nc
        mid = np.asarray(lam_g[:n6]).reshape(nc, N_STATES).T
        dyn = np.asarray(lam_g[n6 : 2 * n6]).reshape(nc, N_STATES).T
        parts = [(at(mid, mc, mf) * r).T.ravel(), at(dyn, mc, mf).T.ravel()]
        pc, pf = coarse.point_times(tc), self.point_times(tf)
        order = np.argsort(pc)
        obs = np.asarray(lam_g[2 * n6 : 2 * n6 + m * (2 * nc + 1)]).reshape(m, 2 * nc + 1)
        parts += [np.interp(pf, pc[order], obs[j][order]) * r_pts for j in range(m)]
        if nl:
            lim = np.asarray(lam_g[2 * n6 + m * (2 * nc + 1) :]).reshape(nc, nl).T
            parts.append((at(lim, mc, mf) * r).T.ravel())
        src = coarse._split(np.asarray(lam_x))
        ends = at(src["X"], tc, tf)
        x = np.zeros((N_STATES, nf + 1))
        x[:, [0, -1]] = ends[:, [0, -1]]  # the fixed boundary states
        lifted = {
            "X": x,
            "U": at(src["U"], tc, tf) * r_pts[: nf + 1],
            "Xm": np.zeros((N_STATES, nf)),
            "Um": at(src["Um"], mc, mf) * r,
        }
        return self._join(lifted), np.concatenate(parts)


@lru_cache(maxsize=32)
def transcription(key: StructureKey) -> Transcription:
    """The NLP for one structure, built once per process and reused (bounded LRU)."""
    return Transcription(key)
