"""The pairwise proof: every two vehicles at least their separation apart at every time.

The distance between vehicles i and j is |p_i(t) - p_j(t)|, both the plans' own piecewise
polynomials. It is bounded by the obstacles' engine: vehicle j's plan is a moving keep-out
(:func:`solvers.obstacles.other_vehicle`, its centre a :class:`solvers.motion.PlanCoordinate`)
and the moving-centre certificate (:func:`solvers.certify.clearance.check_clearance`) runs the
one branch and bound over the other's mesh, rounding included. The mesh that is run over is
the plan with the later arrival (the other is held at its goal after its own), so the proof
covers [0, max(T_i, T_j)].
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from solvers.certify.clearance import ClearanceReport, check_clearance
from solvers.fleet.problem import Fleet
from solvers.interpolant import PiecewisePolynomial
from solvers.obstacles import other_vehicle


@dataclass(frozen=True)
class PairReport:
    """Two vehicles' least distance over continuous time.

    Attributes
    ----------
    a, b : the vehicles' names (a before b in the fleet).
    required : their separation (m).
    min_distance, at_time : the least distance found (m), a value the distance takes, and when.
    lower_bound : the distance is >= this at every time, rounding included (m).
    satisfied : the separation is proven (lower_bound >= required (1 - 1e-6)).
    proven : the search finished within its budget.
    """

    a: str
    b: str
    required: float
    min_distance: float
    at_time: float
    lower_bound: float
    satisfied: bool
    proven: bool

    @classmethod
    def of(cls, a: str, b: str, report: ClearanceReport) -> PairReport:
        return cls(a, b, report.required, report.min_distance, report.at_time,
                   report.lower_bound, report.satisfied, report.proven)  # fmt: skip

    def failure(self) -> str | None:
        """What is wrong, naming the pair and the time (None when proven)."""
        if self.satisfied:
            return None
        if not math.isfinite(self.min_distance):
            return f"vehicles {self.a!r} and {self.b!r}: a plan is not finite"
        if self.min_distance < self.required * (1 - 1e-6):
            return (
                f"vehicles {self.a!r} and {self.b!r} come {self.min_distance:.6g} m apart at "
                f"t = {self.at_time:.6g} s, closer than their separation {self.required:g} m"
            )
        return (
            f"vehicles {self.a!r} and {self.b!r}: the separation {self.required:g} m could not "
            f"be proven (least distance found {self.min_distance:.6g} m at t = "
            f"{self.at_time:.6g} s, proven bound {self.lower_bound:.6g} m)"
        )

    def as_dict(self) -> dict[str, object]:
        return {
            "vehicles": [self.a, self.b],
            "required": self.required,
            "min_distance": self.min_distance,
            "at_time": self.at_time,
            "lower_bound": self.lower_bound,
            "satisfied": self.satisfied,
            "proven": self.proven,
        }


def check_pair(
    a: str, pa: PiecewisePolynomial, b: str, pb: PiecewisePolynomial, required: float,
    time_limit: float = math.inf,
) -> PairReport:  # fmt: skip
    """The proof for one pair: states ``pa``, ``pb`` (rows 0, 1: x, y in m) kept ``required``
    (m) apart on [0, max of their ends]."""
    if pa.tf > pb.tf:
        report = check_clearance(pa, other_vehicle(b, pb, required), time_limit=time_limit)
    else:
        report = check_clearance(pb, other_vehicle(a, pa, required), time_limit=time_limit)
    return PairReport.of(a, b, report)


def check_pairs(
    fleet: Fleet, states: Sequence[PiecewisePolynomial], time_limit: float = math.inf
) -> tuple[PairReport, ...]:
    """Every pair's proof (:func:`check_pair`), pairs (i, j) i < j in order; ``states`` the
    vehicles' plans in the fleet's order."""
    names = fleet.names
    return tuple(
        check_pair(names[i], states[i], names[j], states[j], fleet.required(i, j), time_limit)
        for i, j in fleet.pairs()
    )
