"""Before the indirect method runs: what its start will cost (:func:`start_estimate`, for a
budget to decide whether it is worth starting) and the shooting functions of the common
structures built, loaded compiled or their builds started (:func:`prebuild`)."""

from __future__ import annotations

from collections.abc import Iterable

from solvers.indirect.options import IndirectOptions
from solvers.indirect.shooting import built, shooting_functions
from solvers.model.current import CurrentStructure, current_structure
from solvers.model.problem import Problem
from solvers.model.vehicle import NEROV, VehicleParams

#: Building the shooting functions of S RK4 substeps (the Jacobian of one segment, mapped
#: over K; measured 0.11 s for 40 x 12 on a 2-core machine): about NEWTON_BUILD_SECONDS x
#: (K S / 480)^0.6 (an upper bound: the build grows with S only); its first iteration about
#: NEWTONITER_SECONDS x K S (measured 0.02 s on the VM, 0.005 s compiled), until one has been
#: timed (ITER_SECONDS).
NEWTON_BUILD_SECONDS = 0.5
NEWTONITER_SECONDS = 5e-5
ITER_SECONDS: dict[tuple[int, int], float] = {}
#: The numbers of obstacles :func:`prebuild` prepares by default (as in the examples).
COMMON_OBSTACLES = (0, 1, 2)


def start_estimate(problem: Problem, options: IndirectOptions) -> float:
    """Expected seconds before the indirect method's first Newton iteration ends (building
    its functions for this vehicle and this number of obstacles, if not built yet, and the
    iteration): what a budget must allow for the method to be worth starting."""
    K, S = options.segments, options.substeps
    done = built(problem.vehicle, len(problem.obstacles), K, S, current_structure(problem.water))
    build = 0.0 if done else NEWTON_BUILD_SECONDS * (K * S / 480) ** 0.6
    return build + ITER_SECONDS.get((K, S), NEWTONITER_SECONDS * K * S)


def prebuild(
    obstacles: Iterable[int] = COMMON_OBSTACLES,
    vehicle: VehicleParams = NEROV,
    options: IndirectOptions | None = None,
    *,
    wait: bool = False,
    current: CurrentStructure = None,
) -> dict[int, bool]:
    """Build the shooting functions of the common structures (the default grid, these numbers
    of obstacles; in still water, or in a uniform current with ``current=UNIFORM``) and load
    their compiled library from the cache, or start compiling it in the background
    (``wait``: compile here, for image builds and the CLI). For start-up; returns, per number
    of obstacles, whether the compiled functions are in use."""
    opts = options or IndirectOptions()
    out: dict[int, bool] = {}
    for m in obstacles:
        fns = shooting_functions(vehicle, m, opts.segments, opts.substeps, current)
        out[m] = fns.prepare() if wait else fns.compiled
    return out
