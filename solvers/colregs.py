"""The rules of the road (COLREGs) as geometry: an encounter classified once, its passing side
a keep-out polygon in the vessel's own frame (moved with it by
:class:`solvers.obstacles.moving_zone.MovingZone`, proven like any obstacle).

**Classification** (:func:`classify`), from the vehicle's ("own ship") and the vessel's
velocities where the first-guess path comes closest to the vessel's prediction, as in
MOOS-IvP's AvdColregs and the NTNU colav simulator. The plane is Fossen's NED plane (x north,
y east; a course theta = atan2(v_y, v_x) is clockwise from north, and the body's y axis points
to starboard). Relative bearings are measured clockwise from the bow (starboard positive), in
(-pi, pi]. The vessel's bearing from the vehicle is the
direction it approaches from, -(v_vessel - v_own) (the bearing that stays constant on a
collision course), and the vehicle's bearing from the vessel the opposite direction seen from
its bow. With ``s`` the head-on sector and ``b`` the angle abaft the beam (both 22.5 deg by
default, the literature's; settable):

* no risk: the closest approach is farther than the risk distance, or the two are not closing
  at the start (the closest approach at t = 0), or they move alike;
* head-on (rule 14): each is within ``s`` of dead ahead of the other, and the courses are
  reciprocal within ``s``;
* overtaking (rule 13): the vehicle approaches from more than ``b`` abaft the vessel's beam
  (|bearing| > pi/2 + b); being overtaken: the vessel approaches so;
* crossing (rule 15): otherwise; the vehicle gives way when the vessel is on its starboard
  side (bearing > 0), stands on (rule 17) when on its port side.

The classification is symmetric: the vessel's view of the same encounter swaps give-way and
stand-on and overtaking and being overtaken (the approach bearings' signs are opposite:
sign(v_own x v_vessel) each), and a mirror image swaps give-way and stand-on.

**Keep-outs** (:func:`keep_out`) in the vessel's frame (x ahead, y to starboard; ``a`` its
clearance): give-way crossing, the strip ahead of its bow (x in [0, bow_length a], |y| <= a):
the vehicle passes astern; head-on, the region off its starboard beam (x in [-beam_length a,
beam_length a], y in [0, beam_width a]): the vehicle passes on its port side, port to port;
overtaking, a wider box about it (half-widths ``overtaking_margin`` a). Stand-on and being
overtaken add none (the vessel is expected to give way).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray
from shapely.geometry import Polygon, box

FloatArray = NDArray[np.float64]
Encounter = Literal[
    "head_on", "crossing_give_way", "crossing_stand_on", "overtaking", "overtaken", "none"
]
#: the rule each encounter falls under, and the side the vehicle must pass the vessel on.
RULES: dict[str, str | None] = {
    "head_on": "rule 14", "crossing_give_way": "rule 15", "crossing_stand_on": "rule 17",
    "overtaking": "rule 13", "overtaken": "rule 17", "none": None,
}  # fmt: skip
SIDES: dict[str, str | None] = {
    "head_on": "port", "crossing_give_way": "astern", "overtaking": "clear",
    "crossing_stand_on": None, "overtaken": None, "none": None,
}  # fmt: skip


@dataclass(frozen=True)
class Settings:
    """How encounters are classified and kept.

    Attributes
    ----------
    head_on_sector : s (rad): head-on when each is within s of dead ahead of the other and the
        courses are reciprocal within s (22.5 deg).
    abaft_beam : b (rad): overtaking when approaching from more than b abaft the beam (22.5
        deg: the sternlight's arc of rule 21).
    risk_distance : an encounter only when the closest approach is nearer than this (m);
        None: ``risk_factor`` times the vessel's clearance.
    risk_factor : see ``risk_distance``.
    bow_length : the give-way keep-out's length ahead of the bow, in clearances.
    beam_length, beam_width : the head-on keep-out's half-length along the vessel and its
        width to starboard, in clearances.
    overtaking_margin : the overtaking keep-out's half-width and half-length, in clearances.
    keep_out_clearance : the distance (m) the vehicle keeps from a rule's keep-out (> 0).
    stand_on_weight : standing on (rule 17), the cost of leaving the straight course while
        the vessel is within the risk distance of it (objective units, N^2 s, per m^2 s of
        squared deviation; 0: none).
    """

    head_on_sector: float = math.radians(22.5)
    abaft_beam: float = math.radians(22.5)
    risk_distance: float | None = None
    risk_factor: float = 3.0
    bow_length: float = 6.0
    beam_length: float = 2.0
    beam_width: float = 3.0
    overtaking_margin: float = 1.6
    keep_out_clearance: float = 0.25
    stand_on_weight: float = 1e4

    def risk(self, clearance: float) -> float:
        """The closest approach (m) that counts as a risk for a vessel of this clearance."""
        return self.risk_factor * clearance if self.risk_distance is None else self.risk_distance


@dataclass(frozen=True)
class Classified:
    """One vessel's encounter: its kind, the closest approach of the first-guess path (time s,
    distance m), the bearings (rad, clockwise from each bow) and the vessel's course there."""

    encounter: Encounter
    t_cpa: float
    d_cpa: float
    bearing_of_vessel: float
    bearing_of_vehicle: float
    vessel_course: float

    @property
    def rule(self) -> str | None:
        return RULES[self.encounter]

    @property
    def side_required(self) -> str | None:
        return SIDES[self.encounter]


def wrap(angle: float) -> float:
    """The angle (rad) in (-pi, pi]."""
    a = math.remainder(angle, 2 * math.pi)
    return math.pi if a == -math.pi else a


def clockwise_from(course: float, direction: float) -> float:
    """The relative bearing (rad, clockwise from the bow, starboard positive) of ``direction``
    seen from a bow pointing along ``course`` (both angles of the NED plane, from x to y)."""
    return wrap(direction - course)


def encounter_of(
    own: tuple[float, float], vessel: tuple[float, float], settings: Settings
) -> tuple[Encounter, float, float]:
    """The encounter of two velocities (m/s) that are closing, and the bearings (rad) of the
    vessel from the vehicle and of the vehicle from the vessel (see the module)."""
    rel = (vessel[0] - own[0], vessel[1] - own[1])
    if math.hypot(*rel) == 0 or math.hypot(*own) == 0 or math.hypot(*vessel) == 0:
        return "none", math.nan, math.nan
    own_course, vessel_course = math.atan2(own[1], own[0]), math.atan2(vessel[1], vessel[0])
    from_ = math.atan2(-rel[1], -rel[0])  # where the vessel comes from, seen from the vehicle
    b_vessel = clockwise_from(own_course, from_)
    b_own = clockwise_from(vessel_course, wrap(from_ + math.pi))
    s, abaft = settings.head_on_sector, 0.5 * math.pi + settings.abaft_beam
    reciprocal = abs(wrap(vessel_course - own_course - math.pi)) <= s
    if abs(b_vessel) <= s and abs(b_own) <= s and reciprocal:
        return "head_on", b_vessel, b_own
    if abs(b_own) > abaft:
        return "overtaking", b_vessel, b_own
    if abs(b_vessel) > abaft:
        return "overtaken", b_vessel, b_own
    kind: Encounter = "crossing_give_way" if b_vessel > 0 else "crossing_stand_on"
    return kind, b_vessel, b_own


def near_window(
    path: Callable[[FloatArray], FloatArray],
    vessel: Callable[[FloatArray, int], FloatArray],
    horizon: float,
    radius: float,
    samples: int = 2001,
) -> tuple[float, float] | None:
    """The first and last of ``samples`` times on [0, horizon] (s) where ``path`` is within
    ``radius`` (m) of the vessel (see :func:`classify`), or None where it never is."""
    t = np.linspace(0.0, horizon, samples)
    near = np.flatnonzero(np.hypot(*(path(t) - vessel(t, 0))) <= radius)
    return None if near.size == 0 else (float(t[near[0]]), float(t[near[-1]]))


def classify(
    path: Callable[[FloatArray], FloatArray],
    vessel: Callable[[FloatArray, int], FloatArray],
    horizon: float,
    clearance: float,
    settings: Settings,
    samples: int = 2001,
) -> Classified:
    """The encounter of the first-guess ``path`` (times (n,) -> positions (2, n), m) with a
    vessel (times, derivative order -> (2, n)) of keep-out radius ``clearance`` (m) on
    [0, horizon] (s): classified by the velocities at the closest approach (on ``samples``
    times), none without risk (see the module)."""
    t = np.linspace(0.0, horizon, samples)
    p, o = path(t), vessel(t, 0)
    d = np.hypot(*(p - o))
    k = int(np.argmin(d))
    t_cpa, d_cpa = float(t[k]), float(d[k])
    eps = 1e-4 * horizon
    tt = np.array([max(t_cpa - eps, 0.0), min(t_cpa + eps, horizon)])
    pv = path(tt)
    own = tuple((pv[:, 1] - pv[:, 0]) / (tt[1] - tt[0]))
    ov = vessel(np.array([t_cpa]), 1)[:, 0]
    course = math.atan2(ov[1], ov[0])
    if d_cpa > settings.risk(clearance) or k == 0:
        return Classified("none", t_cpa, d_cpa, math.nan, math.nan, course)
    kind, b_vessel, b_own = encounter_of((own[0], own[1]), (float(ov[0]), float(ov[1])), settings)
    return Classified(kind, t_cpa, d_cpa, b_vessel, b_own, course)


def keep_out(encounter: Encounter, clearance: float, settings: Settings) -> Polygon | None:
    """The rule's keep-out in the vessel's frame (m; see the module), None where it has none."""
    a = clearance
    if encounter == "crossing_give_way":
        return box(0.0, -a, settings.bow_length * a, a)
    if encounter == "head_on":
        half = settings.beam_length * a
        return box(-half, 0.0, half, settings.beam_width * a)
    if encounter == "overtaking":
        m = settings.overtaking_margin * a
        return box(-m, -m, m, m)
    return None


def passage(encounter: Encounter, clearance: float) -> tuple[float, float] | None:
    """The point of the vessel's frame (m) the multi-start's detour passes through: astern of
    a give-way crossing vessel, off a head-on vessel's port beam; None otherwise."""
    reach = 1.5 * clearance + 0.5
    if encounter == "crossing_give_way":
        return (-reach, 0.0)
    if encounter == "head_on":
        return (0.0, -reach)
    return None


def side_taken(local: FloatArray, encounter: Encounter) -> str | None:
    """The side a path passed the vessel on, from its positions seen from the vessel (2, n)
    (x ahead, y to starboard, m): for a crossing, "ahead" or "astern" where it first crosses the
    vessel's course line (y changes sign), for the others "port" or "starboard" where it first
    comes abeam (x changes sign); None when it does neither."""
    along, across = (1, 0) if encounter.startswith("crossing") else (0, 1)
    ahead = local[along] > 0
    change = np.nonzero(ahead[:-1] != ahead[1:])[0]
    if not change.size:
        return None
    k = int(change[0])
    w = local[along, k] / (local[along, k] - local[along, k + 1])
    at = (1 - w) * local[across, k] + w * local[across, k + 1]
    if encounter.startswith("crossing"):
        return "ahead" if at > 0 else "astern"
    return "starboard" if at > 0 else "port"


def seen_from(p: FloatArray, o: FloatArray, v: FloatArray, rest: float) -> FloatArray:
    """Positions p (2, n) seen from a vessel at o (2, n) moving with velocity v (2, n) (m,
    m/s): R(theta)^T (p - o), theta its course (``rest`` where v is zero); x ahead, y to
    starboard."""
    theta = np.where(np.hypot(v[0], v[1]) > 0, np.arctan2(v[1], v[0]), rest)
    c, s = np.cos(theta), np.sin(theta)
    w = p - o
    return np.vstack([c * w[0] + s * w[1], -s * w[0] + c * w[1]])
