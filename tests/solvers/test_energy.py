"""Energy figures against closed forms, and the evaluation at the quadrature nodes of every
interval against evaluation at the nodes' times."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from numpy.polynomial import Polynomial

from solvers.certify.energy import _energy_by_times, energy
from solvers.interpolant import PiecewisePolynomial


def _piecewise(breaks: np.ndarray, funcs: list[Polynomial]) -> PiecewisePolynomial:
    """Global polynomials in t (one per component) as local pieces in s on each interval."""
    deg = max(f.degree() for f in funcs)
    coeffs = np.zeros((breaks.size - 1, len(funcs), deg + 1))
    for k, (a, b) in enumerate(itertools.pairwise(breaks)):
        local = Polynomial([a, b - a])  # t(s)
        for i, f in enumerate(funcs):
            c = f(local).coef
            coeffs[k, i, : c.size] = c
    return PiecewisePolynomial(breaks, coeffs)


def _exact(p: Polynomial, a: float, b: float) -> float:
    q = p.integ()
    return float(q(b) - q(a))


def test_figures_are_the_closed_form_integrals() -> None:
    T = 10.0
    breaks = np.array([0.0, 0.7, 2.0, 5.0, 6.5, 10.0])
    t = Polynomial([0.0, 1.0])
    x, y, psi = 0.1 * t**3 - t, 2 + 0.5 * t**2, 0.01 * t**3
    u, v, r = 1 + 0.2 * t, -0.3 * t**2 + t, Polynomial([0.5])
    X, Y, Z = 3 - t**2, 0.5 * t, Polynomial([2.0])
    states = _piecewise(breaks, [x, y, psi, u, v, r])
    controls = _piecewise(breaks, [X, Y, Z])
    e = energy(states, controls)
    assert e.objective == pytest.approx(_exact(X**2 + Y**2 + Z**2, 0, T), rel=1e-13)
    paper = X * x.deriv() + Y * y.deriv() + Z * psi.deriv()
    assert e.paper_work == pytest.approx(_exact(paper, 0, T), rel=1e-12)
    power = X * u + Y * v + Z * r
    assert e.mechanical_work == pytest.approx(_exact(power, 0, T), rel=1e-12)
    # the positive part: between the real roots of the power polynomial, where it is > 0
    roots = sorted(z.real for z in power.roots() if abs(z.imag) < 1e-12 and 0 < z.real < T)
    edges = [0.0, *roots, T]
    positive = sum(max(0.0, _exact(power, a, b)) for a, b in itertools.pairwise(edges))
    assert e.positive_work == pytest.approx(positive, rel=1e-4)


@pytest.mark.parametrize(("seed", "control_order"), [(3, 3), (4, 4), (5, 1)])
def test_nodes_of_every_interval_agree_with_times(seed: int, control_order: int) -> None:
    """The shared-mesh path (products of the pieces' coefficients, integrated by moments)
    against the quadrature at the nodes' times: quadratic (collocation), cubic (ICS, indirect)
    and constant controls."""
    rng = np.random.default_rng(seed)
    breaks = np.sort(np.concatenate([[0.0, 8.0], rng.uniform(0, 8, 60)]))
    states = PiecewisePolynomial(breaks, rng.normal(size=(breaks.size - 1, 6, 4)))
    controls = PiecewisePolynomial(breaks, rng.normal(size=(breaks.size - 1, 3, control_order)))
    fast, by_times = energy(states, controls), _energy_by_times(states, controls)
    for name in ("objective", "paper_work", "mechanical_work", "positive_work"):
        assert getattr(fast, name) == pytest.approx(getattr(by_times, name), rel=1e-11, abs=1e-9)
    # controls on another mesh than the states': evaluated at the times
    other = PiecewisePolynomial(np.linspace(0.0, 8.0, 5), rng.normal(size=(4, 3, 2)))
    assert energy(states, other) == _energy_by_times(states, other)
