"""Obstacle motion laws: text such as ``"8 + 2*cos(60*t)"`` compiled to CasADi expressions.

A motion law is one coordinate of an obstacle centre as a function of time ``t`` (s). Clients
send it as a string or as a plain number (a static obstacle). :func:`compile_law` turns it into a
:class:`MotionLaw` that holds a CasADi ``SX`` expression of one shared, module-level symbol
(:func:`t_symbol`), so laws of different obstacles can be combined in one NLP, differentiated
symbolically and evaluated quickly on numpy arrays.

The package, one thing per module (no module imports this one):

* :mod:`.grammar` -- the allow-listed grammar, its bounds and why untrusted text is safe;
* :mod:`.law` -- :class:`MotionLaw`: derivatives, CasADi functions, evaluation, pickling;
* :mod:`.numeric` -- the numpy evaluator of a law's CasADi instruction list, and the walk of
  that list (:func:`.numeric.instructions`) other evaluators share;
* :mod:`.enclosure` -- rigorous interval bounds of a law (and its slope) over boxes of time;
* :mod:`.track` -- :class:`TrackCoordinate`: a coordinate given as samples, its C1 cubic
  interpolant and that interpolant's rigorous enclosure;
* :mod:`.plan_path` -- :class:`PlanCoordinate`: a coordinate of another vehicle's plan (its
  piecewise polynomial as it is) and its rigorous enclosure;
* :mod:`.checks` -- :func:`check_law`, the one rule for laws: proven finite, bounded and
  continuous on the whole horizon;
* :mod:`.errors` and :mod:`.symbol` -- :class:`MotionLawError` and the shared symbol ``t``.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence
from functools import lru_cache

import casadi as ca
import numpy as np

from solvers.motion.checks import check_law
from solvers.motion.errors import MotionLawError, excerpt
from solvers.motion.grammar import (
    MAX_CONSTANT,
    MAX_DEPTH,
    MAX_EXPONENT,
    MAX_NODES,
    MAX_SOURCE_LENGTH,
    check_magnitude,
    to_sx,
)
from solvers.motion.law import MotionLaw
from solvers.motion.law import _restore_law as _restore_law  # pickles of the one-file module
from solvers.motion.plan_path import PlanCoordinate, plan_coordinates
from solvers.motion.symbol import T_SYMBOL, t_symbol
from solvers.motion.track import CONSTANT_VELOCITY, TrackCoordinate, track_coordinates

#: One coordinate of an obstacle's motion: a formula, a sampled track's interpolant or another
#: vehicle's plan. Each gives ``source``, ``is_constant``, ``evaluate(t, order)``, ``shifted``,
#: :func:`enclose` and :func:`check_law`.
Motion = MotionLaw | TrackCoordinate | PlanCoordinate


def compile_law(source: str | float | int) -> MotionLaw:
    """Compile a motion law given as text or as a number.

    Parameters
    ----------
    source : str or float or int
        An expression in t such as ``"11 - 2.1*t"`` (grammar in :mod:`.grammar`), or a
        finite number with ``|c| <= MAX_CONSTANT`` for a static coordinate (not a ``bool``).

    Returns
    -------
    MotionLaw
        The law; ``expr`` is a (1, 1) ``SX`` expression of :func:`t_symbol`.

    Raises
    ------
    MotionLawError
        The input is not in the grammar, exceeds a bound (``MAX_SOURCE_LENGTH``,
        ``MAX_NODES``, ``MAX_DEPTH``, ``MAX_CONSTANT``, ``MAX_EXPONENT``) or is a constant
        expression that is not finite (e.g. ``"log(0)"``).
    """
    if isinstance(source, bool | np.bool_):
        raise MotionLawError(f"a motion law must be a string or a number, not the boolean {source}")
    if isinstance(source, numbers.Integral):
        integer = int(source)
        check_magnitude(integer, repr(integer), None)
        return MotionLaw(repr(integer), ca.SX(float(integer)), True)
    if isinstance(source, numbers.Real):
        number = float(source)
        check_magnitude(number, repr(number), None)
        return MotionLaw(repr(number), ca.SX(number), True)
    if not isinstance(source, str):
        raise MotionLawError(
            f"a motion law must be a string or a number, not {type(source).__name__}"
        )
    return _compile_text(str(source))


@lru_cache(maxsize=1024)
def _compile_text(text: str) -> MotionLaw:
    """The text path of :func:`compile_law`, once per distinct text in a process: a request
    is validated, checked and planned with the same compiled law (and its evaluation
    programs), and the next request with the same laws starts from them. A law is immutable
    apart from its caches, so sharing it is safe; rejections are not cached."""
    expr = to_sx(text)
    is_constant = not ca.depends_on(expr, T_SYMBOL)
    law = MotionLaw(text, expr, is_constant)
    if is_constant:
        value = law._constant_value()
        if not math.isfinite(value):
            raise MotionLawError(
                f"motion law {excerpt(text)} is a constant that evaluates to {value}; "
                "it must be a finite number"
            )
    return law


__all__: Sequence[str] = (
    "CONSTANT_VELOCITY",
    "MAX_CONSTANT",
    "MAX_DEPTH",
    "MAX_EXPONENT",
    "MAX_NODES",
    "MAX_SOURCE_LENGTH",
    "T_SYMBOL",
    "Motion",
    "MotionLaw",
    "MotionLawError",
    "PlanCoordinate",
    "TrackCoordinate",
    "check_law",
    "compile_law",
    "plan_coordinates",
    "t_symbol",
    "track_coordinates",
)
