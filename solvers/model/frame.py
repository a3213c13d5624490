"""The local plane of a chart: Fossen's NED plane at an origin on the WGS84 ellipsoid.

x is north and y east (m), so psi is a heading clockwise from north. Positions are mapped by
pyproj with the azimuthal equidistant projection centred on the origin (``+proj=aeqd``, WGS84):
distances and azimuths from the origin are exact, and the scale across them is
(rho / R) / sin(rho / R) ~ 1 + rho^2 / (6 R^2) at a distance rho from it -- 10 ppm (0.1 mm per
10 m) at 50 km. Grid north at a point off the origin's meridian is turned from true north by
the meridian convergence gamma (pyproj's factors), so the heading on the chart is psi + gamma
(:meth:`Frame.true_heading`); gamma is 0.78 deg at 50 km east at 60 deg N.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pyproj import CRS, Proj, Transformer

FloatArray = NDArray[np.float64]

#: Farthest a position may be from the origin (m): the region the frame's accuracy is
#: stated for (the setting AUVPLAN_MAX_FRAME_RADIUS may lower it).
MAX_RADIUS = 50_000.0


@dataclass(frozen=True)
class Frame:
    """The NED plane at (lat0, lon0) (degrees, WGS84)."""

    lat0: float
    lon0: float

    @cached_property
    def crs(self) -> CRS:
        return CRS.from_proj4(
            f"+proj=aeqd +lat_0={self.lat0!r} +lon_0={self.lon0!r} +datum=WGS84 +units=m +no_defs"
        )

    @cached_property
    def _forward(self) -> Transformer:
        return Transformer.from_crs("EPSG:4326", self.crs, always_xy=True)

    @cached_property
    def _inverse(self) -> Transformer:
        return Transformer.from_crs(self.crs, "EPSG:4326", always_xy=True)

    def to_local(self, lat: ArrayLike, lon: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """(x north, y east) (m) of positions (degrees)."""
        east, north = self._forward.transform(
            np.asarray(lon, dtype=float), np.asarray(lat, dtype=float)
        )
        return np.asarray(north, dtype=float), np.asarray(east, dtype=float)

    def to_geo(self, x: ArrayLike, y: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """(lat, lon) (degrees) of local positions (m)."""
        lon, lat = self._inverse.transform(np.asarray(y, dtype=float), np.asarray(x, dtype=float))
        return np.asarray(lat, dtype=float), np.asarray(lon, dtype=float)

    def convergence(self, lat: ArrayLike, lon: ArrayLike) -> FloatArray:
        """The meridian convergence gamma (rad) at positions (degrees): a direction with grid
        azimuth a (clockwise from the x axis) has true azimuth a + gamma."""
        factors = Proj(self.crs).get_factors(
            np.asarray(lon, dtype=float), np.asarray(lat, dtype=float)
        )
        return np.radians(np.asarray(factors.meridian_convergence, dtype=float))

    def true_heading(self, psi: ArrayLike, lat: ArrayLike, lon: ArrayLike) -> FloatArray:
        """The heading on the chart (degrees clockwise from true north, in [0, 360)) of the
        plane's heading psi (rad) at positions (degrees)."""
        h = np.degrees(np.asarray(psi, dtype=float) + self.convergence(lat, lon))
        return np.asarray(np.mod(h, 360.0), dtype=float)
