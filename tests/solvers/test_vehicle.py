"""The one vehicle model against the paper's written-out equations and against physics."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from solvers.model.vehicle import NEROV, coriolis_matrix, dynamics, mass_matrix

finite = st.floats(min_value=-3, max_value=3, allow_nan=False)


@given(st.lists(finite, min_size=9, max_size=9))
@settings(max_examples=200, deadline=None)
def test_nerov_matches_the_written_out_equations(vals: list[float]) -> None:
    x, y, psi, u, v, r, X, Y, Z = vals
    X, Y, Z = 100 * X, 100 * Y, 100 * Z
    got = np.asarray(dynamics(NEROV)([x, y, psi, u, v, r], [X, Y, Z], 0)).ravel()
    want = [
        u * np.cos(psi) - v * np.sin(psi),
        u * np.sin(psi) + v * np.cos(psi),
        r,
        (X + 265 * v * r - (70 + 100 * abs(u)) * u) / 205,
        (Y - 215 * u * r - (100 + 200 * abs(v)) * v) / 265,
        (Z - 50 * u * v - (50 + 100 * abs(r)) * r) / 80,
    ]
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


@given(st.lists(finite, min_size=6, max_size=6))
@settings(max_examples=200, deadline=None)
def test_energy_balance(vals: list[float]) -> None:
    """C is skew-symmetric, so d/dt (nu' M nu / 2) = nu' tau - nu' D(nu) nu."""
    u, v, r, X, Y, Z = vals
    nu = np.array([u, v, r])
    tau = 50 * np.array([X, Y, Z])
    C = np.asarray(coriolis_matrix(NEROV, nu))
    np.testing.assert_allclose(C, -C.T, atol=1e-12)
    nu_dot = np.asarray(dynamics(NEROV)([0, 0, 0.3, u, v, r], tau, 0)).ravel()[3:]
    M = np.asarray(mass_matrix(NEROV))
    power_kinetic = nu @ M @ nu_dot
    D = np.diag([70 + 100 * abs(u), 100 + 200 * abs(v), 50 + 100 * abs(r)])
    np.testing.assert_allclose(power_kinetic, nu @ tau - nu @ D @ nu, rtol=1e-10, atol=1e-9)
