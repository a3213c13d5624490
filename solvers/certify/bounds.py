"""The proof engine: one branch and bound over time boxes for every certificate.

A certificate proves that some function f of the plan's path (a distance, or a distance less a
radius that changes in time) stays at or above a threshold on [0, T]. It provides a
:class:`Bound`: for a set of :class:`~solvers.certify.paths.Boxes`, a rigorous lower bound of f
on each box (outward rounding: f >= it everywhere in the box) and a value f takes in each (at
a sample time, in floating point). :func:`branch_and_bound` runs it:

* every mesh interval is a box (or :attr:`Rule.start_split` of them);
* a round bounds every live box; the smallest sampled value is the best found so far;
* a box is settled once its bound is within a gap of that best (``GAP_RTOL`` of the rule's
  scale, or 1e-5 of the distance between the best and the threshold, whichever is larger),
  once it is a few ulps wide, and (with :attr:`Rule.settle_at_threshold`) once its bound
  reaches the threshold;
* the others are split in ``SPLIT`` (adaptively up to ``MAX_SPLIT`` when few are left, so that
  a round bounds about ``ROUND_BOXES`` boxes), until every box is settled or the work budget
  (boxes alive in a round, evaluations in all, the wall time) is spent.

The bound of all final boxes, settled or not, holds on [0, T] whatever the budget; the search
says whether it finished (``proven``). Everything about a certificate but its bound (the
polish of its closest approach, its report) stays in its own module: a new kind writes a
bound, never a loop.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from solvers.certify.paths import Boxes

FloatArray = NDArray[np.float64]

#: settle a box once its bound is within this fraction of the rule's scale of the smallest
#: value found (or within 1e-5 of the distance between that and the threshold, if larger).
GAP_RTOL = 1e-7
#: most live boxes in one round, and box evaluations in all, of one search: the work budget
#: (deterministic: the same plan gets the same verdict on any machine, under any load).
MAX_BOXES = 400_000
MAX_EVALUATIONS = 6_000_000
#: live boxes are split in SPLIT; with an adaptive split, when few are left, in up to
#: MAX_SPLIT, so that a round evaluates about ROUND_BOXES boxes (a round's cost is mostly
#: numpy's per-call overhead until then, and a 64-fold split tightens a mean-value form
#: 4096-fold in one round).
SPLIT = 4
MAX_SPLIT = 64
ROUND_BOXES = 256

#: per box: (rigorous lower bounds (n,), a value f takes in each box (n,), where (n,) s).
Bound = Callable[[Boxes], tuple[FloatArray, FloatArray, FloatArray]]


@dataclass(frozen=True)
class Rule:
    """How one certificate's search stops.

    Attributes
    ----------
    threshold : the value f must keep (its boxes below it are the report's dips).
    scale : the gap's scale (m): GAP_RTOL (``gap_rtol``) of it.
    cost : evaluations one box costs (the work budget counts them).
    adaptive_split : split the live boxes up to MAX_SPLIT-fold when few are left (else SPLIT).
    start_split : boxes per mesh interval to start with.
    settle_at_threshold : a box whose bound reaches the threshold is settled (its exact
        minimum no longer matters).
    gap_rtol, max_boxes, max_evaluations : the gap and the work budget.
    """

    threshold: float
    scale: float
    cost: int = 1
    adaptive_split: bool = True
    start_split: int = 1
    settle_at_threshold: bool = False
    gap_rtol: float = GAP_RTOL
    max_boxes: int = MAX_BOXES
    max_evaluations: int = MAX_EVALUATIONS


@dataclass
class Search:
    """What a search found.

    Attributes
    ----------
    best, at, width : the smallest sampled value, its time (s) and the width (s) of its box.
    lo, hi, lb : the final boxes (s) and their bounds, settled or not (concatenated).
    evaluations : box evaluations (times the rule's cost).
    proven : the search finished within its budget.
    """

    best: float = math.inf
    at: float = math.nan
    width: float = 0.0
    lo: FloatArray = field(default_factory=lambda: np.zeros(0))
    hi: FloatArray = field(default_factory=lambda: np.zeros(0))
    lb: FloatArray = field(default_factory=lambda: np.zeros(0))
    evaluations: int = 0
    proven: bool = True

    def lower(self, best: float) -> float:
        """The bound on [0, T]: the smallest final bound (and ``best``, a value f takes)."""
        return float(min(np.min(self.lb), best))

    def dips(self, threshold: float) -> tuple[tuple[float, float], ...]:
        """The merged windows (s) of the final boxes whose bound is below ``threshold``."""
        low = self.lb < threshold
        return merge_windows(self.lo[low], self.hi[low])


def branch_and_bound(bound: Bound, breaks: FloatArray, rule: Rule, time_limit: float) -> Search:
    """Run ``bound`` over the mesh ``breaks`` (N + 1,) by ``rule`` for at most ``time_limit``
    s of wall time (see the module)."""
    deadline = time.perf_counter() + time_limit
    boxes = Boxes.of(breaks)
    if rule.start_split > 1:
        boxes = boxes.split(rule.start_split)
    out = Search()
    settled: list[tuple[FloatArray, FloatArray, FloatArray]] = []
    while True:
        lb, value, where = bound(boxes)
        out.evaluations += lb.size * rule.cost
        i = int(np.argmin(value))
        if value[i] < out.best:
            out.best, out.at = float(value[i]), float(where[i])
            out.width = float(boxes.hi[i] - boxes.lo[i])
        gap = max(rule.gap_rtol * rule.scale, 1e-5 * abs(out.best - rule.threshold))
        tiny = (boxes.hi - boxes.lo) <= 4 * np.spacing(np.maximum(np.abs(boxes.hi), 1.0))
        done = (lb >= out.best - gap) | tiny
        if rule.settle_at_threshold:
            done |= lb >= rule.threshold
        settled.append((boxes.lo[done], boxes.hi[done], lb[done]))
        live = ~done
        n_live = int(np.count_nonzero(live))
        if not n_live:
            break
        parts = SPLIT
        if rule.adaptive_split:
            parts = min(MAX_SPLIT, max(SPLIT, ROUND_BOXES // n_live))
        if (
            n_live * parts > rule.max_boxes
            or out.evaluations > rule.max_evaluations
            or time.perf_counter() > deadline
        ):
            out.proven = False
            settled.append((boxes.lo[live], boxes.hi[live], lb[live]))
            break
        boxes = boxes.live(live).split(parts)
    out.lo = np.concatenate([s[0] for s in settled])
    out.hi = np.concatenate([s[1] for s in settled])
    out.lb = np.concatenate([s[2] for s in settled])
    return out


#: a proof's final boxes: (lo (k,), hi (k,) s, margin (k,) m), see :func:`box_margins`.
BoxMargins = tuple[FloatArray, FloatArray, FloatArray]


def box_margins(search: Search, required: float) -> BoxMargins:
    """The final boxes of ``search`` with their bound less ``required`` (m; 0 for a bound that
    is a margin already), rounded down: f - required >= the margin on each box."""
    margin = search.lb - required if required else search.lb.copy()
    if required:
        margin = np.nextafter(margin, -np.inf)
    return search.lo, search.hi, np.asarray(margin, dtype=float)


def merge_windows(lo: FloatArray, hi: FloatArray) -> tuple[tuple[float, float], ...]:
    """The union of the intervals [lo_i, hi_i] as sorted, disjoint windows."""
    if lo.size == 0:
        return ()
    order = np.argsort(lo)
    out: list[list[float]] = []
    for a, b in zip(lo[order], hi[order], strict=True):
        if out and a <= out[-1][1]:
            out[-1][1] = max(out[-1][1], float(b))
        else:
            out.append([float(a), float(b)])
    return tuple((a, b) for a, b in out)
