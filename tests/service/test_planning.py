"""The glue between schemas and solvers, without HTTP."""

from __future__ import annotations

import numpy as np

from schemas.tracking import TrackRequest
from service.work.following import spline_reference


def test_spline_reference_reproduces_a_cubic_exactly() -> None:
    """A not-a-knot cubic spline through samples of a cubic is that cubic, derivatives too."""
    t = np.linspace(0.0, 4.0, 9)
    x = 0.5 * t**3 - t**2 + 2 * t
    req = TrackRequest.model_validate(
        {"reference": {"t": t.tolist(), "x": x.tolist(), "y": (3 * t).tolist()}}
    )
    pp = spline_reference(req)
    tt = np.linspace(0.0, 4.0, 101)
    np.testing.assert_allclose(pp(tt)[0], 0.5 * tt**3 - tt**2 + 2 * tt, atol=1e-10)
    np.testing.assert_allclose(pp(tt, 1)[0], 1.5 * tt**2 - 2 * tt + 2, atol=1e-9)
    np.testing.assert_allclose(pp(tt, 2)[0], 3 * tt - 2, atol=1e-8)
    np.testing.assert_allclose(pp(tt, 1)[1], 3.0, atol=1e-10)
    np.testing.assert_allclose(pp(tt)[2], 0.0, atol=1e-12)
