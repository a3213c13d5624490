"""Piecewise polynomials: the solver's own interpolant of a transcribed trajectory.

A collocation scheme defines, on every mesh interval, a polynomial for the states and one for
the controls (Hermite-Simpson: cubic states, quadratic controls; Legendre-Gauss-Radau of degree
d: states of degree d, controls of degree d - 1). Everything downstream (output sampling, the
continuous-time clearance check, re-simulation, energy integrals, the tracking reference) reads
the trajectory through :class:`PiecewisePolynomial`, never by joining nodes with straight lines.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class PiecewisePolynomial:
    """A vector-valued piecewise polynomial in the local coordinate s = (t - t_k) / h_k.

    Attributes
    ----------
    breaks : shape (N + 1,), strictly increasing mesh times t_0 < ... < t_N.
    coeffs : shape (N, dim, deg + 1), monomial coefficients in s, lowest power first:
        on interval k, value_i(s) = sum_j coeffs[k, i, j] * s**j, s in [0, 1].
    """

    breaks: FloatArray
    coeffs: FloatArray

    def __post_init__(self) -> None:
        if self.breaks.ndim != 1 or self.breaks.size < 2:
            raise ValueError(f"breaks: expected shape (N + 1,), N >= 1, got {self.breaks.shape}")
        if self.coeffs.ndim != 3 or self.coeffs.shape[0] != self.breaks.size - 1:
            raise ValueError(
                f"coeffs: expected shape ({self.breaks.size - 1}, dim, deg + 1), "
                f"got {self.coeffs.shape}"
            )
        if np.any(np.diff(self.breaks) <= 0):
            raise ValueError("breaks: expected strictly increasing times")

    @property
    def dim(self) -> int:
        return int(self.coeffs.shape[1])

    @property
    def degree(self) -> int:
        return int(self.coeffs.shape[2] - 1)

    @property
    def t0(self) -> float:
        return float(self.breaks[0])

    @property
    def tf(self) -> float:
        return float(self.breaks[-1])

    def locate(self, t: FloatArray) -> tuple[NDArray[np.intp], FloatArray, FloatArray]:
        """Interval index, local coordinate s and interval length for each time, shape (n,)."""
        t = np.asarray(t, dtype=float)
        k = np.clip(np.searchsorted(self.breaks, t, side="right") - 1, 0, self.breaks.size - 2)
        h = self.breaks[k + 1] - self.breaks[k]
        return k, (t - self.breaks[k]) / h, h

    def __call__(self, t: FloatArray | float, derivative: int = 0) -> FloatArray:
        """Values (or time derivatives) at times t.

        Parameters
        ----------
        t : shape (n,) or scalar, times inside [t_0, t_N] (outside, the end polynomials are
            extrapolated).
        derivative : 0, 1, 2, ... order of the time derivative.

        Returns
        -------
        shape (dim, n) (or (dim,) for a scalar t).
        """
        scalar = np.ndim(t) == 0
        tt = np.atleast_1d(np.asarray(t, dtype=float))
        k, s, h = self.locate(tt)
        c = self.coeffs[k]  # (n, dim, deg + 1)
        for _ in range(derivative):
            powers = np.arange(1, c.shape[2])
            c = c[:, :, 1:] * powers / h[:, None, None]
        if c.shape[2] == 0:
            out = np.zeros((tt.size, self.dim))
        else:
            out = c[:, :, -1].copy()
            with np.errstate(over="ignore", invalid="ignore"):  # a diverged iterate: inf/NaN
                for j in range(c.shape[2] - 2, -1, -1):
                    out = out * s[:, None] + c[:, :, j]
        res = out.T
        return res[:, 0] if scalar else res

    def component(self, index: int | slice) -> PiecewisePolynomial:
        """The piecewise polynomial of some components only."""
        sel = self.coeffs[:, index, :]
        if sel.ndim == 2:
            sel = sel[:, None, :]
        return PiecewisePolynomial(self.breaks, sel)


def lagrange_to_monomial(points: FloatArray) -> FloatArray:
    """Matrix A, shape (m, m), with monomial coefficients = values @ A for the interpolating
    polynomial through ``points`` (shape (m,)) in s: coeffs[j] = sum_i values[i] * A[i, j]."""
    vander = np.vander(np.asarray(points, dtype=float), increasing=True)  # V[i, j] = p_i**j
    return np.linalg.inv(vander).T


def hermite_pieces(y: FloatArray, dy: FloatArray, h: FloatArray) -> FloatArray:
    """Monomial coefficients in s of the cubic Hermite pieces through values ``y`` (dim, N+1)
    with time derivatives ``dy`` (dim, N+1) at breaks spaced ``h`` (N,): shape (N, dim, 4)."""
    y0, y1 = y[:, :-1], y[:, 1:]
    m0, m1 = dy[:, :-1] * h, dy[:, 1:] * h
    c = np.stack([y0, m0, 3 * (y1 - y0) - 2 * m0 - m1, 2 * (y0 - y1) + m0 + m1], axis=2)
    return np.transpose(c, (1, 0, 2))


@dataclass(frozen=True)
class Trajectory:
    """A transcribed solution read back through the scheme's own interpolant.

    Attributes
    ----------
    states : PiecewisePolynomial of dim 6 over the mesh.
    controls : PiecewisePolynomial of dim 3 over the mesh.
    objective : the scheme's own quadrature of integral (X^2 + Y^2 + Z^2) dt.
    """

    states: PiecewisePolynomial
    controls: PiecewisePolynomial
    objective: float
