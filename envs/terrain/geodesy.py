"""WGS84 geodetic coordinates <-> the project's local frame (paper section II).

The local frame
---------------
Positions are expressed in a local frame about an :class:`Origin` ``(lat_deg, lon_deg, h_m)``:

* ``x`` (metres): east, ``y`` (metres): north. They are the ENU east/north coordinates
  (tangent plane at the origin, WGS84 ellipsoid, computed by :mod:`pymap3d`) of the point's
  *footprint*, i.e. of the point with the same latitude/longitude at height ``origin.h_m``.
  A vertical column in the world is therefore a vertical column in the local frame, and the
  horizontal position does not depend on altitude.
* ``z`` (metres): **altitude above the vertical datum**, the same datum as the DEM (metres above
  the EGM96 geoid for SRTM). It is *not* the strict ENU "up" coordinate.

Why not strict ENU up? Over a 7 km area the strict tangent-plane "up" of a point on the ground
drops below the datum by earth curvature, about ``d**2 / (2 R)`` (< 4 m at 7 km). The radio model
(ITM) handles earth curvature itself from a terrain profile of heights above the datum, and the
MILP's altitude bounds (flight ceiling, clearance over the terrain) are altitudes. Using
altitude for ``z`` keeps the terrain, the radio model and the planner consistent. In strict ENU
an elevated point's east/north would also shift by about ``h * d / R`` (0.5 m for 500 m at 7 km)
against its footprint; the footprint convention avoids that.

The geoid/ellipsoid difference (EGM96 undulation, about +50 m in Scotland) only enters the
horizontal mapping through the footprint height, where it moves positions by ``N * d / R``
(a few centimetres over 7 km); it is ignored. :func:`geodetic_to_enu_strict` and
:func:`enu_strict_to_geodetic` give the textbook ENU transform (ellipsoidal heights, strict up)
for reference and testing.

All functions are vectorised over NumPy arrays (any broadcastable shapes) and return float64
arrays (0-d arrays for scalar input).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pymap3d

__all__ = [
    "Origin",
    "geodetic_to_enu",
    "enu_to_geodetic",
    "geodetic_to_enu_strict",
    "enu_strict_to_geodetic",
    "WGS84_A_M",
    "WGS84_F",
    "meridian_radius_m",
    "prime_vertical_radius_m",
]

WGS84_A_M: float = 6378137.0
"""WGS84 semi-major axis in metres."""
WGS84_F: float = 1.0 / 298.257223563
"""WGS84 flattening."""
_E2: float = WGS84_F * (2.0 - WGS84_F)

# Newton iterations for the footprint inverse: each iteration reduces the height residual by
# a factor of about (d / R)**2 (< 1e-5 for d < 20 km), so 3 iterations reach far below 1 nm.
_INVERSE_ITERATIONS = 3


@dataclass(frozen=True)
class Origin:
    """Origin of a local frame.

    Attributes:
        lat_deg: geodetic latitude in degrees, in [-90, 90].
        lon_deg: longitude in degrees, in [-180, 180].
        h_m: height of the origin in metres. It is the reference height of the footprint used
            for the horizontal mapping (see the module docstring); 0 in the paper.
    """

    lat_deg: float
    lon_deg: float
    h_m: float = 0.0

    def __post_init__(self) -> None:
        for name in ("lat_deg", "lon_deg", "h_m"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
                raise TypeError(f"Origin.{name} must be a real number, got {value!r}")
            if not math.isfinite(float(value)):
                raise ValueError(f"Origin.{name} must be finite, got {value!r}")
            object.__setattr__(self, name, float(value))
        if not -90.0 <= self.lat_deg <= 90.0:
            raise ValueError(f"Origin.lat_deg must be in [-90, 90] degrees, got {self.lat_deg}")
        if not -180.0 <= self.lon_deg <= 180.0:
            raise ValueError(f"Origin.lon_deg must be in [-180, 180] degrees, got {self.lon_deg}")
        if abs(self.lat_deg) > 89.9:
            # ENU about a pole is degenerate (east is undefined); SRTM stops at 60 N anyway.
            raise ValueError(f"Origin.lat_deg {self.lat_deg} is too close to a pole (|lat| > 89.9)")


def meridian_radius_m(lat_deg: float | np.ndarray) -> np.ndarray:
    """WGS84 meridian radius of curvature ``M`` (metres) at geodetic latitude ``lat_deg``."""
    s = np.sin(np.radians(lat_deg))
    return np.asarray(WGS84_A_M * (1.0 - _E2) / (1.0 - _E2 * s * s) ** 1.5, dtype=np.float64)


def prime_vertical_radius_m(lat_deg: float | np.ndarray) -> np.ndarray:
    """WGS84 prime-vertical radius of curvature ``N`` (metres) at geodetic latitude ``lat_deg``."""
    s = np.sin(np.radians(lat_deg))
    return np.asarray(WGS84_A_M / np.sqrt(1.0 - _E2 * s * s), dtype=np.float64)


def _as_f64(*arrays: object) -> list[np.ndarray]:
    out = [np.asarray(a, dtype=np.float64) for a in arrays]
    for a in out:
        if not np.all(np.isfinite(a)):
            raise ValueError("coordinates must be finite (got NaN or inf)")
    return out


def geodetic_to_enu_strict(
    lat_deg: np.ndarray | float,
    lon_deg: np.ndarray | float,
    h_m: np.ndarray | float,
    origin: Origin,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Textbook WGS84 geodetic -> ENU (east, north, strict up), all in metres.

    ``h_m`` and ``origin.h_m`` are ellipsoidal heights here. Thin wrapper over
    :func:`pymap3d.geodetic2enu`.
    """
    lat, lon, h = _as_f64(lat_deg, lon_deg, h_m)
    e, n, u = pymap3d.geodetic2enu(lat, lon, h, origin.lat_deg, origin.lon_deg, origin.h_m, deg=True)
    return np.asarray(e, np.float64), np.asarray(n, np.float64), np.asarray(u, np.float64)


def enu_strict_to_geodetic(
    e_m: np.ndarray | float,
    n_m: np.ndarray | float,
    u_m: np.ndarray | float,
    origin: Origin,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Textbook ENU (east, north, strict up; metres) -> WGS84 (lat deg, lon deg, ellipsoidal h m)."""
    e, n, u = _as_f64(e_m, n_m, u_m)
    lat, lon, h = pymap3d.enu2geodetic(e, n, u, origin.lat_deg, origin.lon_deg, origin.h_m, deg=True)
    return np.asarray(lat, np.float64), np.asarray(lon, np.float64), np.asarray(h, np.float64)


def geodetic_to_enu(
    lat_deg: np.ndarray | float,
    lon_deg: np.ndarray | float,
    h_m: np.ndarray | float,
    origin: Origin,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Geodetic position -> the project's local frame.

    Args:
        lat_deg, lon_deg: geodetic latitude/longitude in degrees (broadcastable shapes).
        h_m: altitude in metres above the vertical datum (e.g. EGM96 geoid, as the DEM).
        origin: the local frame's origin.

    Returns:
        ``(x_m, y_m, z_m)`` of the broadcast shape: east and north in metres (ENU of the
        footprint at ``origin.h_m``) and ``z_m = h_m`` (altitude above the datum). See the
        module docstring.
    """
    lat, lon, h = _as_f64(lat_deg, lon_deg, h_m)
    lat, lon, h = np.broadcast_arrays(lat, lon, h)
    e, n, _ = pymap3d.geodetic2enu(
        lat, lon, np.full(lat.shape, origin.h_m), origin.lat_deg, origin.lon_deg, origin.h_m, deg=True
    )
    return np.asarray(e, np.float64), np.asarray(n, np.float64), np.array(h, dtype=np.float64)


def enu_to_geodetic(
    x_m: np.ndarray | float,
    y_m: np.ndarray | float,
    z_m: np.ndarray | float,
    origin: Origin,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The project's local frame -> geodetic position (inverse of :func:`geodetic_to_enu`).

    Args:
        x_m, y_m: east/north in metres (broadcastable shapes).
        z_m: altitude in metres above the vertical datum.
        origin: the local frame's origin.

    Returns:
        ``(lat_deg, lon_deg, h_m)`` with ``h_m = z_m``. The footprint (the point at height
        ``origin.h_m`` whose ENU east/north are ``x_m, y_m``) is found by a few Newton steps on
        the strict ENU up coordinate, using :func:`pymap3d.enu2geodetic`; the round trip is exact
        to well below a millimetre over tens of kilometres.
    """
    x, y, z = _as_f64(x_m, y_m, z_m)
    x, y, z = np.broadcast_arrays(x, y, z)
    # Footprint: strict-ENU up u such that the ellipsoidal height equals origin.h_m.
    # Start from the spherical drop -d^2 / 2R; dh/du ~= 1 (cos of the normals' angle).
    u = -(x * x + y * y) / (2.0 * WGS84_A_M)
    for _ in range(_INVERSE_ITERATIONS):
        lat, lon, h = pymap3d.enu2geodetic(x, y, u, origin.lat_deg, origin.lon_deg, origin.h_m, deg=True)
        u = u - (np.asarray(h) - origin.h_m)
    lat, lon, _ = pymap3d.enu2geodetic(x, y, u, origin.lat_deg, origin.lon_deg, origin.h_m, deg=True)
    return np.asarray(lat, np.float64), np.asarray(lon, np.float64), np.array(z, dtype=np.float64)
