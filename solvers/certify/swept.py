"""Swept keep-outs: constraints that see an obstacle too fast for the constraint points.

Where an obstacle moves farther than its clearance between two neighbouring constraint points,
constraints at its instantaneous positions cannot see it: a spinning obstacle is sampled at
arbitrary phases (aliasing), and the NLP plans through the disk it sweeps. There the constraint
is put instead on a disk that contains the obstacle's whole motion over the point's cell (the
times closer to that point than to its neighbours): centre c_i, radius rho_i from the rigorous
enclosure of the motion law over the cell, and |p(t_i) - c_i| >= a + rho_i. Conservative where
it is used, and the point itself (rho_i = 0) where the obstacle is slow.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from solvers.certify.clearance import MovingCentre
from solvers.motion.enclosure import enclose

FloatArray = NDArray[np.float64]

#: A point's cell is swept (gets the disk) when its disk's radius exceeds this fraction of the
#: clearance; below, the obstacle's position at the point is constraint enough.
SWEPT_RATIO = 0.5


def swept_disks(
    ob: MovingCentre, times: FloatArray, horizon: float
) -> tuple[FloatArray, FloatArray]:
    """The keep-out disk of every constraint point.

    Parameters
    ----------
    ob : the obstacle.
    times : shape (n,), the constraint points' times (s), any order.
    horizon : T (s); the cells cover [0, T].

    Returns
    -------
    centres : shape (2, n), the disk centres (m): the obstacle's position where it is slow.
    radii : shape (n,), rho_i (m), 0 where the obstacle is slow.
    """
    order = np.argsort(times, kind="stable")
    st = times[order]
    mids = 0.5 * (st[1:] + st[:-1])
    lo = np.concatenate([[0.0], mids])
    hi = np.concatenate([mids, [horizon]])
    ex, ey = enclose(ob.x, lo, hi), enclose(ob.y, lo, hi)
    cx, cy = 0.5 * (ex.lo + ex.hi), 0.5 * (ey.lo + ey.hi)
    # the disk about the box's centre through its corners, padded for the rounding of c and rho
    rho = 0.5 * np.hypot(ex.hi - ex.lo, ey.hi - ey.lo) * (1 + 1e-9) + 1e-12
    use = np.isfinite(rho) & (rho > SWEPT_RATIO * ob.clearance)
    exact = ob.position(st)
    centres = np.where(use, np.vstack([cx, cy]), exact)
    radii = np.where(use, rho, 0.0)
    out_c, out_r = np.empty_like(centres), np.empty_like(radii)
    out_c[:, order], out_r[order] = centres, radii
    return out_c, out_r
