"""The encounter classification: closed cases, and its symmetries as properties.

Properties (hypothesis): the vessel's view of the same encounter (roles swapped) swaps
give-way and stand-on and overtaking and being overtaken, and keeps head-on; a mirror image
swaps give-way and stand-on; a rotation of the whole scene and a common scaling of the speeds
change nothing.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from solvers.colregs import (
    Settings,
    classify,
    encounter_of,
    keep_out,
    passage,
    side_taken,
    wrap,
)
from solvers.direct.search.guesses import initial_guesses
from solvers.model.problem import Problem
from solvers.motion import compile_law
from solvers.obstacles import moving_circle
from solvers.obstacles.moving_zone import MovingZone

S = Settings()
SWAP = {
    "head_on": "head_on", "overtaking": "overtaken", "overtaken": "overtaking",
    "crossing_give_way": "crossing_stand_on", "crossing_stand_on": "crossing_give_way",
    "none": "none",
}  # fmt: skip
MIRROR = {**{k: k for k in SWAP}, "crossing_give_way": "crossing_stand_on",
          "crossing_stand_on": "crossing_give_way"}  # fmt: skip

speeds = st.floats(0.2, 5.0)
angles = st.floats(-math.pi, math.pi)


def _v(speed: float, course: float) -> tuple[float, float]:
    return speed * math.cos(course), speed * math.sin(course)


def _clear_of_boundaries(own: tuple[float, float], vessel: tuple[float, float]) -> None:
    """Leave out the measure-zero boundaries of the sectors (a hair either side differs)."""
    _, b_vessel, b_own = encounter_of(own, vessel, S)
    oc, vc = math.atan2(own[1], own[0]), math.atan2(vessel[1], vessel[0])
    edges = (S.head_on_sector, 0.5 * math.pi + S.abaft_beam)
    for b in (b_vessel, b_own, wrap(vc - oc - math.pi)):
        assume(all(abs(abs(b) - e) > 1e-6 for e in edges))
    assume(abs(b_vessel) > 1e-6 and abs(abs(b_vessel) - math.pi) > 1e-6)
    rel = math.hypot(vessel[0] - own[0], vessel[1] - own[1])
    assume(rel > 1e-3)


@settings(max_examples=400, deadline=None)
@given(speeds, angles, speeds, angles)
def test_the_vessels_view_swaps_the_roles(s1: float, c1: float, s2: float, c2: float) -> None:
    own, vessel = _v(s1, c1), _v(s2, c2)
    _clear_of_boundaries(own, vessel)
    ours = encounter_of(own, vessel, S)[0]
    theirs = encounter_of(vessel, own, S)[0]
    assert theirs == SWAP[ours]


@settings(max_examples=400, deadline=None)
@given(speeds, angles, speeds, angles)
def test_a_mirror_image_swaps_give_way_and_stand_on(
    s1: float, c1: float, s2: float, c2: float
) -> None:
    own, vessel = _v(s1, c1), _v(s2, c2)
    _clear_of_boundaries(own, vessel)
    mirrored = encounter_of((own[0], -own[1]), (vessel[0], -vessel[1]), S)[0]
    assert mirrored == MIRROR[encounter_of(own, vessel, S)[0]]


@settings(max_examples=300, deadline=None)
@given(speeds, angles, speeds, angles, angles, st.floats(0.1, 10.0))
def test_rotation_and_speed_scale_change_nothing(
    s1: float, c1: float, s2: float, c2: float, turn: float, scale: float
) -> None:
    own, vessel = _v(s1, c1), _v(s2, c2)
    _clear_of_boundaries(own, vessel)
    turned = encounter_of(_v(s1 * scale, c1 + turn), _v(s2 * scale, c2 + turn), S)[0]
    assert turned == encounter_of(own, vessel, S)[0]


@pytest.mark.parametrize(
    ("vessel_course", "vessel_speed", "want"),
    [
        (math.pi, 1.0, "head_on"),  # meeting end on
        (math.pi + math.radians(20), 1.0, "head_on"),  # nearly reciprocal
        (-math.pi / 2, 1.0, "crossing_give_way"),  # from the starboard side (+y), heading -y
        (math.pi / 2, 1.0, "crossing_stand_on"),  # from the port side (-y), heading +y
        (0.0, 0.4, "overtaking"),  # a slower vessel ahead on the same course
        (0.0, 2.0, "overtaken"),  # a faster one from astern
    ],
)
def test_the_textbook_cases(vessel_course: float, vessel_speed: float, want: str) -> None:
    """The vehicle heads along x (north in the NED plane: +y, east, is its starboard side) at
    1 m/s from (0, 0) to (20, 0) in 20 s; the vessel's path is set so that the two would meet
    at (10, 0) at t = 10 s."""
    v = np.array(_v(vessel_speed, vessel_course))

    def path(t: np.ndarray) -> np.ndarray:
        return np.vstack([t, np.zeros_like(t)])

    def vessel(t: np.ndarray, order: int) -> np.ndarray:
        if order == 1:
            return np.repeat(v[:, None], t.size, axis=1)
        return np.array([[10.0], [0.0]]) + v[:, None] * (t - 10.0)

    got = classify(path, vessel, 20.0, 2.0, S)
    assert got.encounter == want
    assert got.t_cpa == pytest.approx(10.0, abs=0.02) and got.d_cpa < 0.05


def test_no_risk_when_the_closest_approach_is_far() -> None:
    def path(t: np.ndarray) -> np.ndarray:
        return np.vstack([t, np.zeros_like(t)])

    def vessel(t: np.ndarray, order: int) -> np.ndarray:
        if order == 1:
            return np.vstack([-np.ones_like(t), np.zeros_like(t)])
        return np.vstack([20.0 - t, np.full(t.size, 9.0)])

    assert classify(path, vessel, 20.0, 2.0, S).encounter == "none"  # 9 m > 3 x 2 m
    assert classify(path, vessel, 20.0, 2.0, Settings(risk_distance=10.0)).encounter == "head_on"


def test_keep_outs_and_sides() -> None:
    bow = keep_out("crossing_give_way", 2.0, S)
    assert bow is not None and bow.bounds == (0.0, -2.0, 12.0, 2.0)
    beam = keep_out("head_on", 2.0, S)
    assert beam is not None and beam.bounds[1] == 0.0 and beam.bounds[3] > 0  # starboard: +y
    assert keep_out("crossing_stand_on", 2.0, S) is None
    # a path seen from the vessel (y to starboard): passing down its port side (y < 0), ...
    x = np.linspace(10, -10, 41)
    assert side_taken(np.vstack([x, np.full(x.size, -3.0)]), "head_on") == "port"
    assert side_taken(np.vstack([x, np.full(x.size, 3.0)]), "head_on") == "starboard"
    y = np.linspace(-10, 10, 41)
    assert side_taken(np.vstack([np.full(y.size, -4.0), y]), "crossing_give_way") == "astern"
    assert side_taken(np.vstack([np.full(y.size, 4.0), y]), "crossing_give_way") == "ahead"


def test_the_multi_start_takes_the_required_side_as_given() -> None:
    """Head-on: the vessel's detour to its starboard side (into the rule's keep-out) is left
    out, the rule's detour through its port side added; without the rule both sides stay."""
    x, y = compile_law("26 - 1.0*t"), compile_law("1")
    ship = moving_circle("ship", x, y, 3.0)
    polygon = keep_out("head_on", 3.0, S)
    assert polygon is not None
    rule = MovingZone("ship (rule 14)", x, y, polygon, 0.25, rest=math.pi,
                      passage=passage("head_on", 3.0))  # fmt: skip
    ends = ((0, 0, 0, 0, 0, 0), (24, 0, 0, 0, 0, 0))
    free = [g.label for g in initial_guesses(Problem(*ends, 12.0, (ship,)), 8)]
    assert free == ["straight", "ship:left", "ship:right"]
    ruled = initial_guesses(Problem(*ends, 12.0, (ship, rule)), 8)
    assert [g.label for g in ruled] == [
        "straight", "ship:left", "ship (rule 14):side", "ship:left,ship (rule 14):side"
    ]  # fmt: skip
    # the kept detour and the rule's both pass the ship on its port side (east of it, y > 1)
    t = np.linspace(0.0, 12.0, 401)
    problem = Problem(*ends, 12.0, (ship, rule))
    for g in ruled[1:]:
        p = g.path(problem, t)
        k = int(np.argmin(np.abs(p[0] - (26.0 - t))))
        assert p[1, k] > 1.0, g.label
