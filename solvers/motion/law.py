"""The motion-law object: one coordinate of an obstacle centre as a CasADi expression of time.

A :class:`MotionLaw` holds an ``SX`` expression of the shared symbol
(:func:`solvers.motion.t_symbol`), so laws of different obstacles can be combined in one NLP,
differentiated symbolically and evaluated quickly on numpy arrays. Build one with
:func:`solvers.motion.compile_law`.

Derivatives are CasADi's (``ca.jacobian``), so they are exact, and :meth:`MotionLaw.function`
can be embedded in an NLP. :meth:`MotionLaw.evaluate` runs the CasADi instruction list of the
law (or of a derivative) with numpy ufuncs over blocks of samples (:mod:`.numeric`): the same
IEEE operations, vectorised; anything it does not translate is evaluated by a mapped CasADi
function instead. A law pickles as serialized SX and is re-bound to the receiving process's
shared symbol.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from solvers.motion.errors import MotionLawError
from solvers.motion.numeric import NumpyProgram, numpy_program, run_program
from solvers.motion.symbol import T_SYMBOL

FloatArray = NDArray[np.float64]

# Samples per call of a mapped CasADi function in MotionLaw._evaluate_casadi; a shorter tail is
# padded, or evaluated sample by sample if at most _SMALL_N long. Inputs of at most _SMALL_N
# samples always go to CasADi (cheaper than numpy's per-instruction overhead).
_CHUNK = 1024
_SMALL_N = 16


def _check_order(order: int) -> None:
    if isinstance(order, bool) or order not in (0, 1, 2):
        raise ValueError(f"order must be 0, 1 or 2, got {order!r}")


@dataclass(frozen=True)
class MotionLaw:
    """One coordinate of an obstacle centre as a function of time.

    Build it with :func:`solvers.motion.compile_law`. Laws compare equal (and hash) by their
    ``source``.

    Attributes
    ----------
    source : str
        The text as given; a number is stored as its ``repr``.
    expr : ca.SX, shape (1, 1)
        The law as an expression of :func:`solvers.motion.t_symbol`.
    is_constant : bool
        Whether ``expr`` does not depend on t (a static coordinate).
    """

    source: str
    expr: ca.SX = field(compare=False, repr=False)
    is_constant: bool
    # Derived CasADi objects, built on first use; a plain dict so the dataclass stays frozen.
    _cache: dict[str, Any] = field(
        default_factory=dict, init=False, repr=False, compare=False, hash=False
    )

    def __post_init__(self) -> None:
        if not isinstance(self.expr, ca.SX) or self.expr.shape != (1, 1):
            raise MotionLawError("a motion law must be a scalar casadi SX expression")
        if any(not ca.is_equal(v, T_SYMBOL) for v in ca.symvar(self.expr)):
            raise MotionLawError("a motion law may only depend on the shared symbol t_symbol()")
        if self.is_constant != (not ca.depends_on(self.expr, T_SYMBOL)):
            raise MotionLawError("is_constant does not match the expression")

    def __reduce__(self) -> tuple[Callable[[str, str, bool], MotionLaw], tuple[str, str, bool]]:
        # Pickle (e.g. to a worker process) as serialized SX, re-bound on load to that process's
        # shared symbol; the default would need a CasADi pickle context and a foreign symbol.
        return _restore_law, (self.source, self.expr.serialize(), self.is_constant)

    def shifted(self, t: float) -> MotionLaw:
        """The law on the local time tau = t' - t: t' replaced by (tau + t) (CasADi's
        substitution, so nothing is parsed again); a constant law is itself."""
        if t == 0.0 or self.is_constant:
            return self
        expr = ca.substitute(self.expr, T_SYMBOL, T_SYMBOL + t)
        return MotionLaw(f"({self.source}) at t + {t!r}", expr, False)

    def derivatives(self) -> tuple[ca.SX, ca.SX, ca.SX]:
        """The law and its first two time derivatives.

        Returns
        -------
        p, p_dot, p_ddot : ca.SX, shape (1, 1) each
            Expressions of :func:`solvers.motion.t_symbol`: position, dp/dt and d2p/dt2.
        """
        if "derivatives" not in self._cache:
            # densify: the derivative of e.g. 2*t is a structural zero with no stored value,
            # which a numeric buffer evaluation would otherwise leave unwritten.
            p_dot = ca.densify(ca.jacobian(self.expr, T_SYMBOL))
            p_ddot = ca.densify(ca.jacobian(p_dot, T_SYMBOL))
            self._cache["derivatives"] = (ca.densify(self.expr), p_dot, p_ddot)
        result: tuple[ca.SX, ca.SX, ca.SX] = self._cache["derivatives"]
        return result

    def function(self) -> ca.Function:
        """A CasADi function of time giving the law and its derivatives (built once).

        Returns
        -------
        ca.Function
            ``law(t) -> (p, p_dot, p_ddot)``, input and outputs of shape (1, 1); it can be
            called on numbers or embedded in symbolic (SX/MX) expressions.
        """
        if "function" not in self._cache:
            self._cache["function"] = ca.Function(
                "law", [T_SYMBOL], list(self.derivatives()), ["t"], ["p", "p_dot", "p_ddot"]
            )
        result: ca.Function = self._cache["function"]
        return result

    def scalar_function(self, order: int) -> ca.Function:
        """The law or one derivative alone as an SX function (built once per order).

        Its instruction list is what evaluators walk (:func:`solvers.motion.numeric.instructions`).

        Parameters
        ----------
        order : {0, 1, 2}
            0 for the value, 1 for dp/dt, 2 for d2p/dt2.

        Returns
        -------
        ca.Function
            ``law_d<order>(t) -> d^order p / dt^order``, input and output of shape (1, 1)
            (cheaper than :meth:`function`'s three outputs).
        """
        _check_order(order)
        key = f"order{order}"
        if key not in self._cache:
            self._cache[key] = ca.Function(f"law_d{order}", [T_SYMBOL], [self.derivatives()[order]])
        result: ca.Function = self._cache[key]
        return result

    _scalar_function = scalar_function

    def evaluate(self, times: ArrayLike, order: int = 0) -> FloatArray:
        """The law, or one of its time derivatives, at many times.

        Parameters
        ----------
        times : array_like of float, shape (n,)
            Times in s (any shape is accepted and kept).
        order : {0, 1, 2}
            0 for the value, 1 for dp/dt, 2 for d2p/dt2.

        Returns
        -------
        ndarray of float64, shape (n,)
            Values at ``times`` (same shape as ``times``). Non-finite results (e.g. a log of a
            negative number) are returned as NaN/inf, not raised; see
            :func:`solvers.motion.check_law`.
        """
        _check_order(order)
        t = np.asarray(times, dtype=np.float64)
        flat = np.ascontiguousarray(t.reshape(-1))
        if self.is_constant:
            value = self._constant_value() if order == 0 else 0.0
            return np.full(t.shape, value, dtype=np.float64)
        program = self._program(order)
        if flat.size <= _SMALL_N or program is None:
            return self._evaluate_casadi(flat, order).reshape(t.shape)
        return run_program(program, flat).reshape(t.shape)

    def _evaluate_casadi(self, flat: FloatArray, order: int) -> FloatArray:
        """CasADi's own evaluation: shape (n,) -> (n,), in chunks of a mapped function."""
        n = flat.size
        out = np.empty(n, dtype=np.float64)
        full = n - n % _CHUNK
        if full:
            buf, run = self._mapped_function(order).buffer()
            for s in range(0, full, _CHUNK):
                _bind(buf, flat[s : s + _CHUNK], out[s : s + _CHUNK])
                run()
        tail = n - full
        if 0 < tail <= _SMALL_N:
            buf, run = self.scalar_function(order).buffer()
            for i in range(full, n):
                _bind(buf, flat[i : i + 1], out[i : i + 1])
                run()
        elif tail:
            padded_in = np.full(_CHUNK, flat[-1])
            padded_in[:tail] = flat[full:]
            padded_out = np.empty(_CHUNK, dtype=np.float64)
            buf, run = self._mapped_function(order).buffer()
            _bind(buf, padded_in, padded_out)
            run()
            out[full:] = padded_out[:tail]
        return out

    def _program(self, order: int) -> NumpyProgram | None:
        """The instruction list of :meth:`scalar_function` for numpy, or None if unsupported."""
        key = f"program{order}"
        if key not in self._cache:
            self._cache[key] = numpy_program(self.scalar_function(order))
        result: NumpyProgram | None = self._cache[key]
        return result

    def _mapped_function(self, order: int) -> ca.Function:
        """:meth:`scalar_function` mapped over ``_CHUNK`` samples: (1, _CHUNK) -> (1, _CHUNK)."""
        key = f"map{order}"
        if key not in self._cache:
            self._cache[key] = self.scalar_function(order).map(_CHUNK)
        result: ca.Function = self._cache[key]
        return result

    def _constant_value(self) -> float:
        if "constant" not in self._cache:
            self._cache["constant"] = float(ca.evalf(self.expr))
        result: float = self._cache["constant"]
        return result


@lru_cache(maxsize=1024)
def _restore_law(source: str, serialized: str, is_constant: bool) -> MotionLaw:
    """Unpickle a :class:`MotionLaw`, re-binding its time symbol to :data:`T_SYMBOL`; once per
    process and expression (the same law object, with the CasADi functions it built, for every
    request that sends it again: a law is immutable)."""
    expr = ca.SX.deserialize(serialized)
    symbols = ca.symvar(expr)
    if symbols:
        expr = ca.substitute(expr, ca.vertcat(*symbols), ca.SX.ones(len(symbols)) * T_SYMBOL)
    return MotionLaw(source, expr, is_constant)


def _bind(buf: ca.FunctionBuffer, arg: FloatArray, res: FloatArray) -> None:
    """Point a CasADi function buffer at contiguous float64 input and output arrays (no copy)."""
    # casadi's stub lists a byte-size argument that the SWIG wrapper takes from the buffer.
    buf.set_arg(0, arg.data)  # type: ignore[call-arg]
    buf.set_res(0, res.data)  # type: ignore[call-arg]
