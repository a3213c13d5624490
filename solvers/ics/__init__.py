"""Learned costate models: the paper's "Intelligent Converted Solution" (BRIEF.md section 5),
made exact and safe.

The paper trains a network that maps final states to initial costates, so that a boundary
value problem becomes one forward integration. Here:

* :mod:`solvers.ics.scenario`: the scenario (everything but the goal), its canonical hash,
  the goal region (the model's domain).
* :mod:`solvers.ics.data`: training data from exact BVP solutions (collocation, then the
  indirect method, each goal warm-started from its nearest solved neighbour), or the paper's
  way (costates sampled around a solved BVP, integrated forward, final states recorded).
* :mod:`solvers.ics.model`: a small MLP fitted by scikit-learn, saved as plain weights
  (``.npz``) and a JSON report, evaluated in numpy.
* :mod:`solvers.ics.use`: predict, integrate once, report the terminal error; or polish the
  prediction by Newton into a verified optimal plan; detect goals outside the domain and other
  scenarios.

Why not lambda(0) alone: the state-costate system of this vehicle is violently unstable
forward in time (the heading and yaw-rate costates form a hyperbolic pair driven by the large
position costates): a relative error of 1e-6 in lambda(0) already overflows before t = 10 s.
No regression is that accurate, so the network predicts z = [x; lambda] at a few knot times
(lambda only at t = 0) and the integration runs once over every knot interval (one mapped
call); errors then grow over one interval only. ``knots = 1`` is the paper's lambda(0) alone.
"""

from solvers.ics.model import IcsModel, fit_model, load_model
from solvers.ics.scenario import GoalRegion, scenario_hash
from solvers.ics.use import IcsForward, applicability, ics_forward, ics_plan

__all__ = [
    "GoalRegion",
    "IcsForward",
    "IcsModel",
    "applicability",
    "fit_model",
    "ics_forward",
    "ics_plan",
    "load_model",
    "scenario_hash",
]
