"""The vehicle following its plan, in the service: the Slotine-Li controller simulated on a
plan (a /plan request's ``tracking`` block) or on a posted reference (POST /track); runs in a
worker process.

The controller's nominal current is the one the plan was made in (the request's top-level
``current``; still water for POST /track); the simulated vehicle meets ``tracking.current`` if
given (a mismatch test), else that same current (:mod:`solvers.following`)."""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from scipy.interpolate import CubicSpline

from schemas.plan import Current
from schemas.tracking import TrackRequest
from service.inputs.plan_job import Following
from service.inputs.problems import vehicle_params, water_current
from service.outputs.responses import Body, json_safe
from solvers.budget import Budget
from solvers.direct.planner import PlanResult
from solvers.following import TrackingResult, track
from solvers.interpolant import PiecewisePolynomial
from solvers.model.current import WaterCurrent
from solvers.model.problem import Problem, check_water_on
from solvers.model.vehicle import INPUT_NAMES, STATE_NAMES, VehicleParams

_FIGURES = (
    "rms_position_error",
    "max_position_error",
    "final_position_error",
    "rms_heading_error",
    "max_heading_error",
    "energy_spent",
    "planned_energy",
    "saturation_fraction",
    "max_input_jump",
)


def run_tracking(
    following: Following,
    states: PiecewisePolynomial,
    start: tuple[float, ...],
    model: VehicleParams,
    limits: tuple[float | None, float | None, float | None],
    planned_energy: float | None,
    current: WaterCurrent | None = None,
) -> Body:
    """Simulate the Slotine-Li controller on a reference; the response block (the fields of
    :class:`schemas.response.TrackingOut`, in its order). ``current`` is the water the reference
    was planned in (the controller's model; None = still water)."""
    spec = following.spec
    kd = (spec.kd,) * 3 if isinstance(spec.kd, float) else spec.kd
    off = spec.initial_offset
    res: TrackingResult = track(
        states,
        start,
        model=model,
        plant=following.plant,
        bandwidth=spec.bandwidth,
        kd=kd,
        dt=spec.dt,
        reference=spec.reference,
        segments=spec.segments,
        limits=limits if spec.saturate else (None, None, None),
        initial_offset=(off.x, off.y, off.psi),
        current=current,
        plant_current=following.plant_current,
        planned_energy=planned_energy,
    )
    block: Body = {"t": np.asarray(res.t, dtype=float).tolist()}
    block.update(zip(STATE_NAMES, np.asarray(res.states, dtype=float).tolist(), strict=True))
    block.update(zip(INPUT_NAMES, np.asarray(res.controls, dtype=float).tolist(), strict=True))
    block.update({name: float(getattr(res, name)) for name in _FIGURES})
    block["reference"] = str(res.reference)
    return block


#: Seconds per controller step of a tracking simulation (measured: about 42 us on a 2-core
#: machine, with the simulator's build); updated by every simulation.
_TRACK_STEP_SECONDS = [6e-5]


def attach_tracking(
    body: Body,
    following: Following | None,
    problem: Problem,
    plan: PlanResult,
    budget: Budget | None = None,
) -> None:
    """Simulate the request's tracking (if any) on the returned plan (of ``problem``, on
    [0, problem.horizon]) into ``body["tracking"]``; not when the simulation is expected to
    take longer than what is left of ``budget`` (then a warning says so, and the budget
    records the cut; the plan's status is the plan's)."""
    if following is None:
        return
    steps = max(1, int(np.ceil(problem.horizon / following.spec.dt)))
    expected = steps * _TRACK_STEP_SECONDS[0]
    if budget is not None and not budget.allows(expected):
        budget.cut("tracking", steps=steps, expected=round(expected, 3))
        body["warnings"].append(
            f"tracking was not simulated: its {steps} steps take about {expected:.2g} s and "
            f"{budget.remaining():.2g} s of max_wall_time were left"
        )
        return
    t0 = time.perf_counter()
    body["tracking"] = run_tracking(
        following,
        plan.trajectory.states,
        problem.start,
        problem.vehicle,
        problem.limits,
        plan.energy.objective,
        problem.current,
    )
    per_step = (time.perf_counter() - t0) / steps
    _TRACK_STEP_SECONDS[0] = 0.5 * _TRACK_STEP_SECONDS[0] + 0.5 * per_step


def spline_reference(req: TrackRequest) -> PiecewisePolynomial:
    """A posted reference (t, x, y, psi) as a C2 cubic spline, shape (3,) per time."""
    ref = req.reference
    t = np.asarray(ref.t, dtype=float)
    psi = np.zeros_like(t) if ref.psi is None else np.asarray(ref.psi, dtype=float)
    values = np.vstack([ref.x, ref.y, psi]).T  # (n, 3)
    cs = CubicSpline(t, values, axis=0, bc_type="not-a-knot")
    h = np.diff(t)
    # scipy: c[m, k, i] multiplies (t - t_k)**(3 - m); ours: coeffs[k, i, j] multiplies s**j
    coeffs = np.stack([cs.c[3 - j] * (h**j)[:, None] for j in range(4)], axis=2)
    return PiecewisePolynomial(t, coeffs)


def run_track(payload: dict[str, Any]) -> dict[str, Any]:
    """POST /track in a worker: track a posted reference with the Slotine-Li controller."""
    req = TrackRequest.model_validate(payload)
    reference = spline_reference(req)
    if req.start is not None:
        start = req.start.as_tuple()
    else:
        eta = reference(0.0)
        eta_dot = reference(0.0, 1)
        c, s = np.cos(eta[2]), np.sin(eta[2])
        start = (
            float(eta[0]),
            float(eta[1]),
            float(eta[2]),
            float(c * eta_dot[0] + s * eta_dot[1]),
            float(-s * eta_dot[0] + c * eta_dot[1]),
            float(eta_dot[2]),
        )
    limits = (req.limits.X, req.limits.Y, req.limits.Z)
    current = reference_current(req, req.current, "current")
    spec = req.tracking
    plant = None if spec.plant is None else vehicle_params(spec.plant)
    following = Following(spec, plant, reference_current(req, spec.current, "tracking.current"))
    block = run_tracking(
        following, reference, start, vehicle_params(req.vehicle), limits, None, current
    )
    return dict(json_safe(block))


def reference_current(req: TrackRequest, given: Current | None, where: str) -> WaterCurrent | None:
    """A /track request's current, compiled and checked finite and bounded on the region of
    the reference (:func:`solvers.model.problem.check_water_on`); ProblemError at ``where``."""
    water = water_current(given, where)
    ref = req.reference
    check_water_on(water, np.vstack([ref.x, ref.y]), ref.t[-1], where)
    return water
