"""The obstacle protocol: what a kind of obstacle provides to each stage of planning.

Every stage that meets obstacles goes through :class:`Obstacle` and nothing else: the NLP's
keep-out rows (:class:`KeepOutShape` builds them once per structure, :meth:`Obstacle.keep_out`
gives their parameters and bounds per solve, in a slice of the NLP's parameter vector the
obstacle owns), the indirect method's barrier (:meth:`Obstacle.barrier`, or None: the kind has
no costate term and the method says so), the continuous-time certificate
(:meth:`Obstacle.certify`), the multi-start's detours and homotopy classes
(:meth:`Obstacle.detours`, :meth:`Obstacle.winding`), the admission checks
(:meth:`Obstacle.check`, :meth:`Obstacle.check_ends`), a replanning window's copy
(:meth:`Obstacle.window`) and what a picture draws (:meth:`Obstacle.sketch`).

The kinds live one per module beside this one (:mod:`.circle`, :mod:`.track`). Nothing here
imports a kind, the problem or a solver.
"""

from __future__ import annotations

from collections.abc import Hashable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import casadi as ca
import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from shapely.geometry.base import BaseGeometry

    from solvers.certify.clearance import ClearanceReport, MovingCentre
    from solvers.interpolant import PiecewisePolynomial

FloatArray = NDArray[np.float64]
#: A detour of the multi-start: the vehicle's path is pushed by (dx, dy) (m) at t_peak (s).
Detour = tuple[float, float, float]
#: A boundary state the admission checks look at: (field name, state (6,), time s).
End = tuple[str, Sequence[float], float]


@dataclass(frozen=True)
class KeepOutRows:
    """A kind's part of the NLP, symbolic: its parameters (a column: its slice of the NLP's
    parameter vector), its constraint rows (a column; bounds from :meth:`Obstacle.keep_out`)
    and its own decision variables (a column, possibly empty: e.g. separating directions;
    started by :meth:`Obstacle.keep_out_start`)."""

    parameters: ca.SX
    rows: ca.SX
    variables: ca.SX


class KeepOutShape(Protocol):
    """What fixes a kind's keep-out rows in the NLP (hashable: part of the NLP's structure key).

    ``rows`` builds its :class:`KeepOutRows` from the vehicle's positions pos (2, n) at the
    NLP's n constraint points. ``pointwise`` rows are one per constraint point, in the points'
    order, and no variables (their multipliers can then be interpolated onto a finer mesh)."""

    @property
    def pointwise(self) -> bool: ...

    def rows(self, pos: ca.SX) -> KeepOutRows: ...


@dataclass(frozen=True)
class KeepOut:
    """One solve's numbers for a kind's rows: its slice of the parameter vector and the rows'
    lower and upper bounds (shapes as :meth:`KeepOutShape.rows` builds them)."""

    parameters: FloatArray
    lower: FloatArray
    upper: FloatArray


@dataclass(frozen=True)
class Sketch:
    """What a picture or the page draws of an obstacle at given times.

    Attributes
    ----------
    kind : the kind's name ("circle", "track").
    name, clearance : the obstacle and its keep-out distance (m).
    centres : shape (2, n), the keep-out circle's centre at the times (m).
    samples : shape (3, k), the reported (t, x, y) within the times' range (a track), or
        shape (3, 0).
    rings : a static polygon's rings (each part's exterior, then its holes), each shape
        (2, k) (m); ``holes`` says which are holes.
    radii : shape (n,), the keep-out's radius at the times when it changes in time (an
        uncertain track's), else None (the radius is ``clearance``).
    outline_only : the rings bound where the vehicle may be (the region: its edge is drawn),
        not an area it keeps out of (a zone: filled).
    moving : a polygon that moves (a moving zone's), its outline at each of the times, each
        shape (2, k) (m); empty for a kind without one.
    """

    kind: str
    name: str
    clearance: float
    centres: FloatArray
    samples: FloatArray
    rings: tuple[FloatArray, ...] = ()
    holes: tuple[bool, ...] = ()
    radii: FloatArray | None = None
    outline_only: bool = False
    moving: tuple[FloatArray, ...] = ()

    def radius(self, k: int) -> float:
        """The keep-out's radius at the k-th time (m)."""
        return self.clearance if self.radii is None else float(self.radii[k])


class Obstacle(Protocol):
    """One obstacle of a problem, of any kind. ``name`` is unique in the problem,
    ``clearance`` (m) the distance the vehicle's reference point keeps from it."""

    @property
    def name(self) -> str: ...

    @property
    def clearance(self) -> float: ...

    @property
    def kind(self) -> str: ...

    @property
    def shape(self) -> KeepOutShape: ...

    def check(self, index: int, horizon: float, ends: Sequence[End]) -> None:
        """Raise ProblemError (at ``("obstacles", index, ...)`` or an end's field) if the
        obstacle cannot be planned around on [0, horizon] from and to the ``ends``."""
        ...

    def check_ends(self, ends: Sequence[End]) -> None:
        """Raise ProblemError at an end's field if that end is inside the keep-out at its
        time: the part of :meth:`check` a replanning window adds to its mission's (whose
        laws and geometry are proven already)."""
        ...

    def window(self, t: float) -> Obstacle:
        """The same obstacle (its kind, clearance, widening and all) on the local time
        tau = t' - t of a replanning window that starts at mission time ``t`` (s); a static
        obstacle is itself."""
        ...

    def screened(self, paths: Sequence[FloatArray]) -> Obstacle:
        """The obstacle as the NLP needs it near these candidate paths (each (2, n), m): a
        kind made of parts leaves out the parts far from all of them; the certificate still
        measures all of it. Itself for a kind of one part."""
        ...

    def widened(self, by: float) -> Obstacle:
        """The same obstacle with its clearance grown by ``by`` (m)."""
        ...

    def identity(self) -> Hashable:
        """What must stay the same for a remembered solution to be reused."""
        ...

    def reach(self, horizon: float) -> FloatArray:
        """Points (2, k) (m) the obstacle covers on [0, horizon] (the region a current is
        checked on)."""
        ...

    def distances(self, pos: FloatArray, times: FloatArray) -> FloatArray:
        """Distance (n,) (m) of the positions pos (2, n) at times (n,) from the obstacle."""
        ...

    def keep_out(
        self, times: FloatArray, horizon: float, margin: float = 0.0, swept: bool = False
    ) -> KeepOut:
        """The rows' numbers at the NLP's constraint points ``times`` (n,), the clearance
        grown by ``margin`` (m); ``swept``: kept out of what the obstacle sweeps between
        points where that is more than the clearance."""
        ...

    def keep_out_start(self, times: FloatArray, pos: FloatArray) -> FloatArray:
        """Start values of the kind's own NLP variables for a path at positions pos (2, n) at
        the constraint points ``times`` (n,); shape (0,) when it has none."""
        ...

    def barrier(self) -> MovingCentre | None:
        """The indirect method's barrier: a circle of radius ``clearance`` about a moving
        centre, or None if the kind has no costate term."""
        ...

    def certify(self, states: PiecewisePolynomial, time_limit: float) -> ClearanceReport:
        """Rigorous continuous-time lower bound of the distance from the path (rows 0, 1 of
        ``states``) to the obstacle, rounding included."""
        ...

    def detours(self, t: FloatArray, line: FloatArray, line_v: FloatArray) -> tuple[Detour, ...]:
        """The multi-start's detours past the obstacle (left first, then right) of the
        straight line ``line`` (2, n) with velocity ``line_v`` (2, n) at times ``t`` (n,)."""
        ...

    def winding(self, t: FloatArray, p: FloatArray) -> tuple[int, ...]:
        """Which side the path p (2, n) at times t (n,) passes the obstacle (or each of its
        parts): floor(W / 2 pi) of its winding angle W about it."""
        ...

    def anchors(self) -> FloatArray:
        """A static obstacle's points, one inside each of its parts, that a path's sides
        are measured about (shape (2, k), m); shape (2, 0) for a moving one or the region."""
        ...

    def outline(self) -> BaseGeometry | None:
        """A static obstacle's area for the multi-start's routes around it (shapely, m),
        None for a moving one."""
        ...

    def sketch(self, times: FloatArray) -> Sketch:
        """What is drawn at ``times`` (n,)."""
        ...

    def leg_distance(self, a: FloatArray, b: FloatArray) -> tuple[float, FloatArray] | None:
        """A static obstacle's exact distance (m) from the straight leg a -> b (each (2,), m)
        and the leg's point nearest it, (-1, that point) where the leg enters it; None for a
        moving obstacle (the leg's samples in time measure it)."""
        ...


def screened(obstacles: Sequence[Obstacle], paths: Sequence[FloatArray]) -> tuple[Obstacle, ...]:
    """Every obstacle as the NLP needs it near the candidate ``paths`` (each (2, n), m)
    (:meth:`Obstacle.screened`)."""
    return tuple(ob.screened(paths) for ob in obstacles)


def is_screened(screened_: Sequence[Obstacle], full: Sequence[Obstacle]) -> bool:
    """Whether a screening left something out (an obstacle is not the one it came from)."""
    return any(a is not b for a, b in zip(screened_, full, strict=True))


def barriers(obstacles: Sequence[Obstacle]) -> tuple[MovingCentre, ...] | None:
    """Every obstacle's indirect-method barrier (:meth:`Obstacle.barrier`), in order; None
    when one of them has none (the indirect method cannot plan among them)."""
    out = tuple(ob.barrier() for ob in obstacles)
    return None if any(b is None for b in out) else out  # type: ignore[return-value]


def without_barrier(obstacles: Sequence[Obstacle]) -> list[str]:
    """The names of the obstacles that have no barrier (no costate term)."""
    return [ob.name for ob in obstacles if ob.barrier() is None]
