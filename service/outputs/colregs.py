"""The answer's ``colregs``: per vessel its encounter, the rule, the side required and the side
the plan took (scanned on the plan's own interpolant, seen from the vessel), the closest
approaches and whether the plan keeps the vessel and its rule's keep-out, proven
(:class:`schemas.colregs.ColregsOut`)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from service.inputs.colregs import VesselRule
from solvers.certify.clearance import ClearanceReport
from solvers.colregs import seen_from, side_taken
from solvers.result import PlanResult

#: samples of the plan's path the side is read on
SIDE_SAMPLES = 4001


def colregs_answer(
    rules: Sequence[VesselRule], horizon: float, result: PlanResult
) -> list[dict[str, Any]]:
    """The ``colregs`` list of a plan on [0, ``horizon``] (s) among the vessels' ``rules``."""
    t = np.linspace(0.0, horizon, SIDE_SAMPLES)
    p = np.asarray(result.trajectory.states(t), dtype=float)[:2]
    reports = {r.name: r for r in result.clearance}
    return [_one(rule, t, p, reports) for rule in rules]


def _one(
    rule: VesselRule, t: np.ndarray, p: np.ndarray, reports: dict[str, ClearanceReport]
) -> dict[str, Any]:
    found = rule.classified
    x, y = rule.motion
    o = np.vstack([x.evaluate(t, 0), y.evaluate(t, 0)])
    v = np.vstack([x.evaluate(t, 1), y.evaluate(t, 1)])
    local = seen_from(p, o, v, found.vessel_course)
    side = None if found.encounter == "none" else side_taken(local, found.encounter)
    own = reports.get(rule.name)
    keep = reports.get(rule.zone.name) if rule.zone is not None else None
    proven = _proven(own) and (rule.zone is None or _proven(keep))
    return {
        "name": rule.name,
        "encounter": found.encounter,
        "rule": found.rule,
        "side_required": found.side_required if rule.zone is not None else None,
        "side_taken": side,
        "keep_out": None if rule.zone is None else rule.zone.name,
        "t_cpa": found.t_cpa,
        "d_cpa": found.d_cpa,
        "plan_t_cpa": _finite(own.at_time) if own is not None else None,
        "plan_d_cpa": _finite(own.min_distance) if own is not None else None,
        "proven": bool(proven),
        "note": rule.note,
        "keep_out_polygon": None if rule.zone is None else _ring(rule.zone.geometry),
    }


def _ring(geometry: Any) -> dict[str, list[float]]:
    """A keep-out's outline in the vessel's frame (x ahead, y to starboard, m)."""
    xy = np.asarray(geometry.exterior.coords, dtype=float)
    return {"x": xy[:, 0].tolist(), "y": xy[:, 1].tolist()}


def _proven(report: ClearanceReport | None) -> bool:
    return report is not None and report.satisfied and report.proven


def _finite(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None
