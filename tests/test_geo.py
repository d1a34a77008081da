"""Tests of envs.terrain.geodesy: Origin validation, geodetic <-> local frame, strict ENU."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from envs.terrain.geodesy import (
    WGS84_A_M,
    Origin,
    enu_strict_to_geodetic,
    enu_to_geodetic,
    geodetic_to_enu,
    geodetic_to_enu_strict,
    meridian_radius_m,
    prime_vertical_radius_m,
)

ORIGINS = [
    Origin(55.88, -2.3717, 0.0),
    Origin(63.4, 10.32, 0.0),  # the paper's origin
    Origin(-33.9, 151.2, 45.0),
    Origin(0.0, 179.99, 0.0),  # next to the antimeridian
    Origin(42.6, 1.3, 1500.0),
]


def test_origin_validation() -> None:
    o = Origin(55.0, -2.0)
    assert o.h_m == 0.0 and isinstance(o.lat_deg, float)
    with pytest.raises(dataclasses.FrozenInstanceError):
        o.lat_deg = 1.0  # type: ignore[misc]
    for bad in [dict(lat_deg=91.0, lon_deg=0.0), dict(lat_deg=-90.5, lon_deg=0.0), dict(lat_deg=0.0, lon_deg=180.5),
                dict(lat_deg=float("nan"), lon_deg=0.0), dict(lat_deg=0.0, lon_deg=0.0, h_m=float("inf")),
                dict(lat_deg=89.95, lon_deg=0.0)]:
        with pytest.raises(ValueError):
            Origin(**bad)  # type: ignore[arg-type]
    with pytest.raises(TypeError):
        Origin("55", 0.0)  # type: ignore[arg-type]
    with pytest.raises(TypeError):
        Origin(True, 0.0)  # type: ignore[arg-type]


@pytest.mark.parametrize("origin", ORIGINS, ids=str)
def test_round_trip_20km_box_below_1mm(origin: Origin) -> None:
    rng = np.random.default_rng(1)
    x = rng.uniform(-10_000, 10_000, 2000)
    y = rng.uniform(-10_000, 10_000, 2000)
    z = rng.uniform(-100, 3000, 2000)
    lat, lon, h = enu_to_geodetic(x, y, z, origin)
    x2, y2, z2 = geodetic_to_enu(lat, lon, h, origin)
    assert np.max(np.hypot(x2 - x, y2 - y)) < 1e-3
    np.testing.assert_array_equal(z2, z)
    np.testing.assert_array_equal(h, z)  # z is the altitude above the datum


@settings(max_examples=50, deadline=None)
@given(
    lat0=st.floats(-60, 60), lon0=st.floats(-180, 180),
    dlat=st.floats(-0.09, 0.09), dlon=st.floats(-0.09, 0.09), h=st.floats(-400, 9000),
)
def test_round_trip_geodetic_first(lat0: float, lon0: float, dlat: float, dlon: float, h: float) -> None:
    origin = Origin(lat0, lon0)
    lat, lon = lat0 + dlat, lon0 + dlon
    x, y, z = geodetic_to_enu(lat, lon, h, origin)
    lat2, lon2, h2 = enu_to_geodetic(x, y, z, origin)
    # 1e-9 degrees is about 0.1 mm.
    assert abs(lat2 - lat) < 1e-9
    assert abs(((lon2 - lon) + 180) % 360 - 180) < 1e-9
    assert h2 == h


@pytest.mark.parametrize("origin", ORIGINS[:3], ids=str)
def test_known_points_north_and_east(origin: Origin) -> None:
    m = float(meridian_radius_m(origin.lat_deg))
    n = float(prime_vertical_radius_m(origin.lat_deg))
    lat, lon, _ = enu_to_geodetic(0.0, 1000.0, 0.0, origin)
    assert abs(float(lon) - origin.lon_deg) < 1e-12
    # 1 km north: dlat = 1000 / (M + h0) (rad), the footprint being at the origin's height;
    # second-order terms are below 1 mm.
    assert abs((float(lat) - origin.lat_deg) - math.degrees(1000.0 / (m + origin.h_m))) < 1e-8
    assert 110_570 < m * math.pi / 180 < 111_700  # metres per degree of latitude (equator..pole)
    lat, lon, _ = enu_to_geodetic(1000.0, 0.0, 0.0, origin)
    expected = math.degrees(1000.0 / ((n + origin.h_m) * math.cos(math.radians(origin.lat_deg))))
    assert abs((float(lon) - origin.lon_deg) - expected) < 1e-8


def test_meridian_radius_values() -> None:
    # WGS84: M(0) = a (1 - e^2), M(90) = a / sqrt(1 - e^2).
    assert float(meridian_radius_m(0.0)) == pytest.approx(6_335_439.327, abs=1e-3)
    assert float(meridian_radius_m(90.0)) == pytest.approx(6_399_593.626, abs=1e-3)
    assert float(prime_vertical_radius_m(0.0)) == pytest.approx(WGS84_A_M, abs=1e-9)


def test_horizontal_position_does_not_depend_on_altitude() -> None:
    o = ORIGINS[0]
    x0, y0, _ = geodetic_to_enu(55.93, -2.30, 0.0, o)
    x1, y1, z1 = geodetic_to_enu(55.93, -2.30, 500.0, o)
    assert float(x0) == pytest.approx(float(x1), abs=1e-9) and float(y0) == pytest.approx(float(y1), abs=1e-9)
    assert float(z1) == 500.0
    # Strict ENU would move the elevated point by about h d / R.
    e0, n0, _ = geodetic_to_enu_strict(55.93, -2.30, 0.0, o)
    e1, n1, _ = geodetic_to_enu_strict(55.93, -2.30, 500.0, o)
    d = math.hypot(float(e0), float(n0))
    assert math.hypot(float(e1 - e0), float(n1 - n0)) == pytest.approx(500.0 * d / 6.371e6, rel=0.05)


def test_strict_enu_matches_footprint_and_curvature_drop() -> None:
    o = ORIGINS[0]
    x = np.array([0.0, 3000.0, 7000.0, 5000.0])
    y = np.array([0.0, 4000.0, 7000.0, -2000.0])
    lat, lon, _ = enu_to_geodetic(x, y, 0.0, o)
    e, n, u = geodetic_to_enu_strict(lat, lon, np.full(4, o.h_m), o)
    np.testing.assert_allclose(e, x, atol=1e-6)
    np.testing.assert_allclose(n, y, atol=1e-6)
    d2 = x**2 + y**2
    np.testing.assert_allclose(u, -d2 / (2 * 6.38e6), rtol=0.01, atol=1e-6)  # earth curvature, < 8 m at 10 km
    lat2, lon2, h2 = enu_strict_to_geodetic(e, n, u, o)
    np.testing.assert_allclose(lat2, lat, atol=1e-11)
    np.testing.assert_allclose(h2, o.h_m, atol=1e-6)


def test_vectorised_broadcasting_and_errors() -> None:
    o = ORIGINS[0]
    x = np.linspace(0, 7000, 6).reshape(2, 3)
    lat, lon, h = enu_to_geodetic(x, 100.0, 250.0, o)
    assert lat.shape == lon.shape == h.shape == (2, 3)
    xs, ys, zs = geodetic_to_enu(lat, lon, h, o)
    assert xs.shape == (2, 3)
    np.testing.assert_allclose(xs, x, atol=1e-6)
    lat0, lon0, h0 = enu_to_geodetic(0.0, 0.0, 0.0, o)
    assert np.ndim(lat0) == 0 and float(lat0) == pytest.approx(o.lat_deg, abs=1e-12)
    with pytest.raises(ValueError, match="finite"):
        enu_to_geodetic(np.nan, 0.0, 0.0, o)
    with pytest.raises(ValueError, match="finite"):
        geodetic_to_enu(55.0, np.inf, 0.0, o)
