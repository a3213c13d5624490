"""A water current: the earth-frame velocity field V_c(x, y, t) = (Vx, Vy) of the water (m/s).

Each component is a number or a text in the motion-law grammar (:mod:`solvers.motion.grammar`)
with the vehicle's position ``x``, ``y`` (m) allowed beside ``t`` (s) -- only here: an obstacle's
law is a function of time alone. :func:`compile_current` parses both with the allow-list walker
(no ``eval``) into one ``SX`` expression of the shared symbols, which
:func:`solvers.model.vehicle.dynamics` composes with the state (Fossen's relative-velocity model).

:func:`check_current` rejects, before any solve, a field that is not finite or is faster than
``MAX_CURRENT_SPEED`` on a grid over the region and horizon a plan can use; between the grid's
points the plan's re-simulation (which integrates the vehicle in the field) is the check.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any, Literal

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from solvers.motion.errors import MotionLawError, excerpt
from solvers.motion.grammar import check_magnitude, to_sx
from solvers.motion.symbol import T_SYMBOL, X_SYMBOL, Y_SYMBOL

FloatArray = NDArray[np.float64]

#: The names a current's component may use, and their symbols.
CURRENT_VARIABLES: dict[str, ca.SX] = {"t": T_SYMBOL, "x": X_SYMBOL, "y": Y_SYMBOL}
#: Largest |V_c| accepted on the check's grid (m/s); ocean currents are below 3 m/s.
MAX_CURRENT_SPEED = 20.0
#: Points per axis of the check's grid in x and y (and in t for an unsteady field).
CHECK_POINTS = 25


#: A uniform field in a structure (see :data:`CurrentStructure`).
UNIFORM: Literal["uniform"] = "uniform"


class CurrentError(MotionLawError):
    """A current that cannot be used. ``axis`` is "x" or "y" (the component), or None."""

    def __init__(self, message: str, axis: str | None = None, column: int | None = None):
        super().__init__(message, column)
        self.axis = axis

    def __reduce__(self) -> tuple[Any, ...]:
        return (type(self), (str(self), self.axis, self.column))


@dataclass(frozen=True)
class WaterCurrent:
    """Earth-frame water velocity V_c(x, y, t) = (Vx, Vy), m/s.

    Build it with :func:`compile_current`; currents compare equal (and hash) by their sources.

    Attributes
    ----------
    x, y : the components' texts (a number as its ``repr``).
    expr : ca.SX, shape (2, 1), in the shared symbols x, y (m) and t (s).
    uniform : no dependence on x, y.  steady : no dependence on t.
    """

    x: str
    y: str
    expr: ca.SX = field(compare=False, repr=False)
    uniform: bool = field(compare=False)
    steady: bool = field(compare=False)
    _cache: dict[str, Any] = field(
        default_factory=dict, init=False, repr=False, compare=False, hash=False
    )

    def __reduce__(self) -> tuple[Callable[[str, str], WaterCurrent], tuple[str, str]]:
        # to a worker process as its texts, compiled again there (cached per process)
        return compile_current, (self.x, self.y)

    @property
    def still(self) -> bool:
        """Whether the field is identically zero (both components the number 0)."""
        return bool(self.expr[0].is_zero() and self.expr[1].is_zero())

    def function(self) -> ca.Function:
        """``vc(x, y, t) -> V_c[2]``, evaluable on rows of points (CasADi maps them)."""
        if "f" not in self._cache:
            self._cache["f"] = ca.Function(
                "current", [X_SYMBOL, Y_SYMBOL, T_SYMBOL], [self.expr], ["x", "y", "t"], ["v"]
            )
        f: ca.Function = self._cache["f"]
        return f

    def velocity(self, x: ArrayLike, y: ArrayLike, t: ArrayLike) -> FloatArray:
        """V_c at the points (x, y, t), broadcast together to n points: shape (2, n), m/s."""
        xb, yb, tb = np.broadcast_arrays(
            *(np.atleast_1d(np.asarray(a, dtype=float)).ravel() for a in (x, y, t))
        )
        n = xb.size
        if n == 0:
            return np.zeros((2, 0))
        out = self.function().map(n)(xb[None, :], yb[None, :], tb[None, :])
        return np.asarray(out, dtype=float).reshape(2, n)

    def uniform_inputs(self, t: ArrayLike) -> FloatArray:
        """(Vx, Vy, dVx/dt, dVy/dt) at times t (n,) of a field uniform in space: shape (4, n),
        the current input of :func:`solvers.model.vehicle.uniform_dynamics`."""
        if not self.uniform:
            raise ValueError("uniform_inputs: the field depends on the position")
        tt = np.atleast_1d(np.asarray(t, dtype=float)).ravel()
        if "uniform" not in self._cache:
            rate = ca.jacobian(self.expr, T_SYMBOL)
            self._cache["uniform"] = ca.Function("uniform", [T_SYMBOL], [self.expr, rate])
        if tt.size == 0:
            return np.zeros((4, 0))
        v, dv = self._cache["uniform"].map(tt.size)(tt[None, :])
        return np.vstack([np.asarray(v, dtype=float), np.asarray(dv, dtype=float)])

    def symbolic(self, x: ca.SX, y: ca.SX, t: ca.SX) -> ca.SX:
        """V_c at a symbolic point: shape (2, 1), an expression of x, y, t."""
        out: ca.SX = self.function()(x, y, t)
        return out

    def window(self, t: float) -> WaterCurrent | None:
        """The field on a window's local time (mission time - t): itself when steady; None
        when a formula changes in time (its text is not shifted)."""
        return self if self.steady or t == 0.0 else None

    def symbolic_rates(self, x: ca.SX, y: ca.SX, t: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX]:
        """(V_c (2, 1), dV_c/d(x, y) (2, 2), dV_c/dt (2, 1)) at a symbolic point (x, y, t each
        scalar expressions); a gridded field gives its own derivative splines."""
        v = self.symbolic(x, y, t)
        return v, ca.jacobian(v, ca.vertcat(x, y)), ca.jacobian(v, t)


#: What a current adds to the structure of an NLP or of the shooting functions: nothing in
#: still water (None); UNIFORM for a field uniform in space, whose numbers are inputs (one
#: structure for all of them); a field that varies in space itself, compiled in (one
#: structure per field).
CurrentStructure = WaterCurrent | Literal["uniform"] | None


def flowing(current: WaterCurrent | None) -> WaterCurrent | None:
    """The current, or None for still water (absent, or both components the number 0)."""
    return None if current is None or current.still else current


def current_structure(water: WaterCurrent | None) -> CurrentStructure:
    """None in still water, UNIFORM for a field uniform in space, else the field itself."""
    water = flowing(water)
    if water is None:
        return None
    return UNIFORM if water.uniform else water


def compile_current(x: str | float | int, y: str | float | int) -> WaterCurrent:
    """Compile a current's components, each a number or a text in t, x and y.

    Raises
    ------
    CurrentError
        A component outside the grammar or its bounds (``axis`` names it), or a constant
        that is not finite.
    """
    sources = (_source(x, "x"), _source(y, "y"))
    return _compile(*sources)


def _source(value: str | float | int, axis: str) -> str:
    if isinstance(value, bool | np.bool_) or not isinstance(value, str | numbers.Real):
        raise CurrentError(
            f"current.{axis}: expected a number or an expression in t, x and y, "
            f"got {type(value).__name__}",
            axis,
        )
    if isinstance(value, str):
        return value
    number = float(value)
    try:
        check_magnitude(number, repr(number), None)
    except MotionLawError as exc:
        raise CurrentError(str(exc), axis) from exc
    return repr(int(value)) if isinstance(value, numbers.Integral) else repr(number)


@lru_cache(maxsize=256)
def _compile(x: str, y: str) -> WaterCurrent:
    parts = []
    for axis, text in (("x", x), ("y", y)):
        try:
            expr = to_sx(text, CURRENT_VARIABLES)
        except MotionLawError as exc:
            raise CurrentError(str(exc), axis, exc.column) from exc
        if not ca.depends_on(expr, ca.vertcat(*CURRENT_VARIABLES.values())):
            value = float(ca.evalf(expr))
            if not math.isfinite(value):
                raise CurrentError(
                    f"current.{axis} {excerpt(text)} is a constant that evaluates to {value}; "
                    "it must be a finite number",
                    axis,
                )
        parts.append(expr)
    expr = ca.vertcat(*parts)
    uniform = not ca.depends_on(expr, ca.vertcat(X_SYMBOL, Y_SYMBOL))
    steady = not ca.depends_on(expr, T_SYMBOL)
    return WaterCurrent(x, y, expr, uniform, steady)


def check_current(current: WaterCurrent, corners: FloatArray, horizon: float) -> None:
    """Reject a field that is not finite, or faster than MAX_CURRENT_SPEED, on a grid.

    Parameters
    ----------
    corners : shape (2, k), points (m) the plan's region must cover (start, goal, obstacle
        centres); the grid spans their bounding box grown by half its size plus 10 m, and
        holds their own coordinates.
    horizon : T (s); an unsteady field is sampled on [0, T].

    Raises
    ------
    CurrentError naming the component, the point and the value.
    """
    lo, hi = corners.min(axis=1), corners.max(axis=1)
    pad = 0.5 * (hi - lo) + 10.0
    xs, ys = (  # the points themselves too: a field singular at the start is caught there
        np.union1d(np.linspace(lo[i] - pad[i], hi[i] + pad[i], CHECK_POINTS), corners[i])
        for i in range(2)
    )
    ts = np.array([0.0]) if current.steady else np.linspace(0.0, horizon, CHECK_POINTS)
    if current.uniform:
        xs, ys = xs[:1], ys[:1]
    X, Y, T = np.meshgrid(xs, ys, ts, indexing="ij")
    v = current.velocity(X.ravel(), Y.ravel(), T.ravel())
    for i, axis in enumerate("xy"):
        bad = ~np.isfinite(v[i]) | (np.abs(v[i]) > MAX_CURRENT_SPEED)
        if np.any(bad):
            k = int(np.argmax(bad))
            source = current.x if axis == "x" else current.y
            raise CurrentError(
                f"V{axis} = {excerpt(source)} is {v[i, k]:.6g} m/s at x = "
                f"{X.ravel()[k]:.6g} m, y = {Y.ravel()[k]:.6g} m, t = {T.ravel()[k]:.6g} s; "
                f"it must be finite with |V| <= {MAX_CURRENT_SPEED:g} m/s over the region the "
                "plan may use",
                axis,
            )
