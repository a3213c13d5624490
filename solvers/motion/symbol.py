"""The one time symbol every motion law is an expression of.

Laws of different obstacles share it, so they can be combined in one NLP and differentiated
with respect to the same ``t``; a law pickled to another process is re-bound to that process's
symbol (:func:`solvers.motion.law._restore_law`).
"""

from __future__ import annotations

import casadi as ca

#: The one time symbol (s) every law is an expression of.
T_SYMBOL: ca.SX = ca.SX.sym("t")


def t_symbol() -> ca.SX:
    """The shared time symbol.

    Returns
    -------
    ca.SX, shape (1, 1)
        The symbol every :attr:`MotionLaw.expr` is an expression of.
    """
    return T_SYMBOL


#: The position symbols (m) of a water current's field V_c(x, y, t) (:mod:`solvers.model.current`);
#: a motion law may not use them.
X_SYMBOL: ca.SX = ca.SX.sym("x")
Y_SYMBOL: ca.SX = ca.SX.sym("y")
