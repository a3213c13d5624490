"""Numpy evaluation of the instruction list of a scalar CasADi SX function ``t -> y``.

CasADi evaluates a mapped function one sample at a time; running its instruction list with
numpy ufuncs on blocks of samples gives the same IEEE operations, vectorised (several times
faster for transcendental-heavy laws). Only the opcodes of ``_NP_UNARY``, ``_NP_BINARY`` and
``OP_IF_ELSE_ZERO`` are translated; for a function that uses any other opcode
:func:`numpy_program` gives None and the caller evaluates it with CasADi itself.

:func:`instructions` walks the instruction list once, in work-vector slots, for any evaluator
of the same function (this one, or one over another number type such as intervals).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import casadi as ca
import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

# Samples per block of the numpy evaluator (bounds its work memory to sz_w * 8 * _NP_CHUNK bytes).
_NP_CHUNK = 8192


class Instruction(NamedTuple):
    """One step of the algorithm of a scalar SX function, in slots of its work vector.

    Attributes
    ----------
    op : int
        CasADi opcode (``ca.OP_INPUT``, ``ca.OP_OUTPUT``, ``ca.OP_CONST``, ``ca.OP_SIN``, ...).
    output : int
        Work slot written; 0 (unused) for ``OP_OUTPUT``.
    inputs : tuple of int
        Work slots read, in operand order: () for ``OP_INPUT`` and ``OP_CONST``, one for
        ``OP_OUTPUT`` and unary operations, two for binary ones (``OP_IF_ELSE_ZERO``: the
        condition, then the value).
    constant : float
        The value of ``OP_CONST``; 0.0 otherwise.
    """

    op: int
    output: int
    inputs: tuple[int, ...]
    constant: float


def instructions(f: ca.Function) -> tuple[int, tuple[Instruction, ...]] | None:
    """The instruction list of a scalar SX function ``t -> y``, checked for an evaluator.

    Parameters
    ----------
    f : ca.Function
        An SX function of one (1, 1) input and one (1, 1) output, e.g.
        :meth:`solvers.motion.MotionLaw.scalar_function`.

    Returns
    -------
    (work_size, steps) or None
        ``work_size`` is the length of the work vector (``f.sz_w()``), ``steps`` the
        instructions in execution order; every slot they use is in ``[0, work_size)`` and
        exactly one is ``OP_OUTPUT``. None if that does not hold.
    """
    size = int(f.sz_w())
    steps: list[Instruction] = []
    for k in range(f.n_instructions()):
        op = int(f.instruction_id(k))
        ins = tuple(int(i) for i in f.instruction_input(k))
        outs = [int(i) for i in f.instruction_output(k)]
        # For OP_INPUT ``ins`` is (input, nonzero) and for OP_OUTPUT ``outs`` is (output,
        # nonzero); both are 0 for a scalar function. Everything else is a work-vector slot.
        if op == ca.OP_INPUT:
            step = Instruction(op, outs[0], (), 0.0)
        elif op == ca.OP_OUTPUT:
            step = Instruction(op, 0, ins[:1], 0.0)
        elif op == ca.OP_CONST:
            step = Instruction(op, outs[0], (), float(f.instruction_constant(k)))
        else:
            step = Instruction(op, outs[0], ins, 0.0)
        slots = step.inputs if op == ca.OP_OUTPUT else (step.output, *step.inputs)
        if any(not 0 <= i < size for i in slots):
            return None
        steps.append(step)
    if sum(step.op == ca.OP_OUTPUT for step in steps) != 1:
        return None
    return size, tuple(steps)


_K_INPUT, _K_OUTPUT, _K_CONST, _K_UNARY, _K_BINARY, _K_IF_ELSE_ZERO = range(6)
# (kind, ufunc, output slot, first input slot, second input slot, constant)
_Step = tuple[int, Callable[..., Any], int, int, int, float]
# (work slots, steps)
NumpyProgram = tuple[int, tuple[_Step, ...]]


def _twice(x: FloatArray, out: FloatArray) -> FloatArray:
    return np.multiply(x, 2.0, out=out)


_NP_UNARY: dict[int, Callable[..., Any]] = {
    ca.OP_NEG: np.negative,
    ca.OP_TWICE: _twice,
    ca.OP_SQ: np.square,
    ca.OP_INV: np.reciprocal,
    ca.OP_SQRT: np.sqrt,
    ca.OP_SIN: np.sin,
    ca.OP_COS: np.cos,
    ca.OP_TAN: np.tan,
    ca.OP_EXP: np.exp,
    ca.OP_LOG: np.log,
    ca.OP_FABS: np.fabs,
    ca.OP_SIGN: np.sign,
    ca.OP_NOT: np.logical_not,
}


def _fmin(x: Any, y: Any, out: Any) -> Any:
    """CasADi's fmin, signed zeros included: of +0 and -0 it keeps the first (numpy's fmin
    may return -0, and atan2 then lands on the other side of its branch cut)."""
    out[...] = np.where((x == 0) & (y == 0), x, np.fmin(x, y))
    return out


def _fmax(x: Any, y: Any, out: Any) -> Any:
    """CasADi's fmax, signed zeros as in :func:`_fmin`."""
    out[...] = np.where((x == 0) & (y == 0), x, np.fmax(x, y))
    return out


_NP_BINARY: dict[int, Callable[..., Any]] = {
    ca.OP_ADD: np.add,
    ca.OP_SUB: np.subtract,
    ca.OP_MUL: np.multiply,
    ca.OP_DIV: np.divide,
    ca.OP_POW: np.power,
    ca.OP_CONSTPOW: np.power,
    ca.OP_ATAN2: np.arctan2,
    ca.OP_FMIN: _fmin,
    ca.OP_FMAX: _fmax,
    ca.OP_LT: np.less,
    ca.OP_LE: np.less_equal,
    ca.OP_EQ: np.equal,
    ca.OP_NE: np.not_equal,
    ca.OP_AND: np.logical_and,
    ca.OP_OR: np.logical_or,
}


def numpy_program(f: ca.Function) -> NumpyProgram | None:
    """Translate a scalar SX function ``t -> y`` to numpy steps; None if it cannot be."""
    walked = instructions(f)
    if walked is None:
        return None
    size, walk = walked
    unused = np.positive
    steps: list[_Step] = []
    for op, o, ins, c in walk:
        step: _Step
        if op == ca.OP_INPUT:
            step = (_K_INPUT, unused, o, 0, 0, 0.0)
        elif op == ca.OP_OUTPUT:
            step = (_K_OUTPUT, unused, 0, ins[0], 0, 0.0)
        elif op == ca.OP_CONST:
            step = (_K_CONST, unused, o, 0, 0, c)
        elif op in _NP_UNARY:
            step = (_K_UNARY, _NP_UNARY[op], o, ins[0], 0, 0.0)
        elif op in _NP_BINARY or op == ca.OP_IF_ELSE_ZERO:
            kind = _K_IF_ELSE_ZERO if op == ca.OP_IF_ELSE_ZERO else _K_BINARY
            step = (kind, _NP_BINARY.get(op, unused), o, ins[0], ins[1], 0.0)
        else:
            return None
        steps.append(step)
    return size, tuple(steps)


def run_program(program: NumpyProgram, flat: FloatArray) -> FloatArray:
    """Run numpy steps on times of shape (n,); returns shape (n,)."""
    size, steps = program
    n = flat.size
    out = np.empty(n, dtype=np.float64)
    work = np.empty((max(size, 1), min(n, _NP_CHUNK)), dtype=np.float64)
    with np.errstate(all="ignore"):
        for s in range(0, n, _NP_CHUNK):
            e = min(n, s + _NP_CHUNK)
            w = work[:, : e - s]
            for kind, fn, o, a, b, c in steps:
                if kind == _K_BINARY:
                    fn(w[a], w[b], out=w[o])
                elif kind == _K_UNARY:
                    fn(w[a], out=w[o])
                elif kind == _K_CONST:
                    w[o].fill(c)
                elif kind == _K_INPUT:
                    w[o] = flat[s:e]
                elif kind == _K_OUTPUT:
                    out[s:e] = w[a]
                else:
                    w[o] = np.where(w[a] != 0, w[b], 0.0)
    return out
