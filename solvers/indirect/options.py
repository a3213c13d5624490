"""The indirect method's settings (:class:`IndirectOptions`), a given initial guess
(:class:`InitialGuess`) and its result (:class:`IndirectResult`), with the method's constants."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from solvers.result import Trajectory

FloatArray = NDArray[np.float64]

#: Newton stops when max |residual| (scaled) falls below this.
NEWTON_ABSTOL = 1e-9
NEWTON_MAX_ITER = 40
#: Iterations allowed to the first try at eps_final straight from a given guess (it takes 3-6
#: on case 1; when it fails the full continuation runs).
DIRECT_MAX_ITER = 12
#: Number of tightening steps of the bound continuation.
CONTINUATION_STEPS = 6
#: Times a failed continuation step may be halved before giving up.
CONTINUATION_HALVINGS = 5
#: The barrier's relaxation threshold delta per unit of eps.
BARRIER_DELTA_PER_EPS = 1.0

#: Rounds of clearance back-off after the continuation.
MAX_BACKOFFS = 3

FORMULATION = "relaxed log-barrier interior penalty with continuation in its weight"

Laws = tuple[tuple[str, str], ...]


@dataclass(frozen=True)
class IndirectOptions:
    """Settings of the indirect solve.

    Attributes
    ----------
    segments : K, shooting segments of equal length.
    substeps : RK4 steps per segment.
    eps_start, eps_final : relative barrier weight at the first and last continuation stage.
    eps_factor : ratio between stages (< 1).
    samples : output samples over [0, T], both ends included.
    max_wall_time : seconds (when no ``budget`` is given to the solve); no Newton iteration
        starts after that, nor one expected to end after it.
    backoffs : rounds of clearance back-off after the continuation (0: none, the solution of
        the barrier problem at the nominal clearances, as a learned costate model needs).
    direct : from a given guess (a collocation plan, a learned model) try eps_final at once
        first, and run the continuation from eps_start only when that fails.
    plan_margins : from a collocation plan, start from its clearance margins (up to
        MARGIN_FROM_PLAN of each clearance; the back-off adds to them); False: from none.
    """

    segments: int = 40
    substeps: int = 12
    eps_start: float = 1e-3
    eps_final: float = 1e-5
    eps_factor: float = 0.1
    samples: int = 201
    max_wall_time: float = 30.0
    backoffs: int = MAX_BACKOFFS
    direct: bool = True
    plan_margins: bool = True

    def __post_init__(self) -> None:
        if self.backoffs < 0:
            raise ValueError(f"expected backoffs >= 0, got {self.backoffs}")
        if self.segments < 2 or self.substeps < 1 or self.samples < 2:
            raise ValueError(
                f"expected segments >= 2, substeps >= 1, samples >= 2, got "
                f"{self.segments}, {self.substeps}, {self.samples}"
            )
        if not (0 < self.eps_final <= self.eps_start and 0 < self.eps_factor < 1):
            raise ValueError("expected 0 < eps_final <= eps_start and 0 < eps_factor < 1")


@dataclass(frozen=True)
class InitialGuess:
    """A given multiple-shooting initial guess (instead of a collocation plan or a cold start).

    Attributes
    ----------
    states, costates : shape (6, K), x and lam at the segment starts t_k = k T / K.
    j_ref : the reference objective that scales the barrier weight (w = eps J_ref / T).
    label : how the guess was made (reported as the warm start).
    """

    states: FloatArray
    costates: FloatArray
    j_ref: float
    label: str


@dataclass(frozen=True)
class IndirectResult:
    """Solution of the necessary conditions.

    Attributes
    ----------
    converged : Newton met its tolerance at the last stage and the solution is finite.
    residual_norm : 2-norm of the unscaled shooting residual (continuity + final state).
    iterations : Newton iterations, summed over all stages.
    objective : integral tau' tau dt of the solution (RK4 quadrature on the shooting grid).
    times : shape (n,), uniform samples over [0, T], both ends included.
    states : shape (6, n), x(t).
    costates : shape (6, n), lam(t).
    controls : shape (3, n), tau(t) = clip(-(1/2) (df/dtau)' lam, -b, b).
    warm_start : "collocation multipliers" or "continuation".
    trajectory : the solution as piecewise cubic Hermite polynomials on the RK4 grid (states
        with x_dot = f, controls with their exact rates), for verification and sampling.
    formulation : how obstacles are handled.
    history : one entry per continuation stage (eps, objective, iterations, residual).
    solve_time : seconds.
    clearance_margins : shape (m,), how far each clearance was backed off (m).
    codegen : the shooting functions ran compiled (C) at the end, not on CasADi's VM.
    """

    converged: bool
    residual_norm: float
    iterations: int
    objective: float
    times: FloatArray
    states: FloatArray
    costates: FloatArray
    controls: FloatArray
    warm_start: str
    trajectory: Trajectory
    formulation: str
    history: list[dict[str, Any]] = field(default_factory=list)
    solve_time: float = 0.0
    clearance_margins: FloatArray = field(default_factory=lambda: np.zeros(0))
    codegen: bool = False
