"""Geodesy and angle conventions (SPEC.md section 2.2 and 3.3)."""
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose
from pyproj import Geod

from companion.frames import (
    GeodesyError,
    GridProjection,
    LocalNedFrame,
    ccw_from_bow_to_cw_bearing_deg,
    cw_bearing_to_ccw_from_bow_deg,
    signed_bearing_deg,
    utm_epsg,
    utm_zone,
    wrap_180_deg,
    wrap_pi,
)

GEOD = Geod(ellps="WGS84")


@pytest.mark.parametrize(
    "angle, expected",
    [(0.0, 0.0), (math.pi, -math.pi), (-math.pi, -math.pi), (3 * math.pi / 2, -math.pi / 2), (7.0, 7.0 - 2 * math.pi)],
)
def test_wrap_pi_range(angle, expected):
    assert wrap_pi(angle) == pytest.approx(expected)


@pytest.mark.parametrize("angle, expected", [(350.0 - 10.0, -20.0), (10.0 - 350.0, 20.0), (180.0, -180.0), (-190.0, 170.0), (720.0, 0.0)])
def test_wrap_180(angle, expected):
    assert wrap_180_deg(angle) == pytest.approx(expected)


@pytest.mark.parametrize("ccw, cw", [(0.0, 0.0), (90.0, -90.0), (270.0, 90.0), (-30.0, 30.0), (180.0, 180.0), (-180.0, 180.0), (350.0, 10.0)])
def test_lidar_ccw_to_clockwise_bearing(ccw, cw):
    assert ccw_from_bow_to_cw_bearing_deg(ccw) == pytest.approx(cw)
    assert ccw_from_bow_to_cw_bearing_deg(cw_bearing_to_ccw_from_bow_deg(cw)) == pytest.approx(cw)


def test_signed_bearing_is_half_open_at_minus_180():
    assert signed_bearing_deg(-180.0) == 180.0
    assert signed_bearing_deg(540.0) == 180.0
    assert signed_bearing_deg(-0.0) == 0.0


def test_utmk_false_origin_is_exact():
    # EPSG:5179: TM with lat_0 = 38 N, lon_0 = 127.5 E, x_0 = 1 000 000, y_0 = 2 000 000 (GRS80).
    grid = GridProjection(5179)
    e, n = grid.to_grid(38.0, 127.5)
    assert_allclose([e, n], [1_000_000.0, 2_000_000.0], atol=1e-6)
    lat, lon = grid.to_geodetic(1_000_000.0, 2_000_000.0)
    assert_allclose([lat, lon], [38.0, 127.5], atol=1e-9)


def test_utm_known_points():
    # On the equator at a central meridian: easting 500 000 m, northing 0 (north) or 10 000 000 (south).
    e, n = GridProjection(32631).to_grid(0.0, 3.0)
    assert_allclose([e, n], [500_000.0, 0.0], atol=1e-6)
    e, n = GridProjection(32733).to_grid(-1e-12, 15.0)
    assert_allclose([e, n], [500_000.0, 10_000_000.0], atol=1e-3)


@pytest.mark.parametrize(
    "lat, lon, zone, epsg",
    [(0.0, 3.0, 31, 32631), (-33.9, 151.2, 56, 32756), (52.0, 4.3, 31, 32631), (60.0, 5.0, 32, 32632),
     (78.0, 15.0, 33, 32633), (37.7, -122.4, 10, 32610)],
)
def test_utm_zone_selection_with_exceptions(lat, lon, zone, epsg):
    assert utm_zone(lat, lon) == zone
    assert utm_epsg(lat, lon) == epsg


def test_auto_projection_is_utmk_in_korea_and_utm_elsewhere():
    assert LocalNedFrame(35.1336, 129.1030).epsg == 5179
    assert LocalNedFrame(52.0, 4.3).epsg == 32631
    assert LocalNedFrame(35.1336, 129.1030, projection="utm").epsg == 32652


@pytest.mark.parametrize("origin", [(35.1336, 129.1030), (37.5, 126.0), (52.0, 4.3), (-33.9, 151.2)])
@pytest.mark.parametrize("azimuth_deg, dist_m", [(0.0, 100.0), (90.0, 100.0), (45.0, 1000.0), (200.0, 500.0)])
def test_local_ned_is_true_north_and_metric(origin, azimuth_deg, dist_m):
    lat0, lon0 = origin
    frame = LocalNedFrame(lat0, lon0)
    lon, lat, _ = GEOD.fwd(lon0, lat0, azimuth_deg, dist_m)
    north, east = frame.to_ned(lat, lon)
    expected = [dist_m * math.cos(math.radians(azimuth_deg)), dist_m * math.sin(math.radians(azimuth_deg))]
    assert_allclose([north, east], expected, atol=0.005 * dist_m / 1000.0 + 0.001)
    back = frame.to_geodetic(north, east)
    assert_allclose(back, [lat, lon], atol=1e-9)


def test_grid_convergence_would_cost_metres_without_correction():
    frame = LocalNedFrame(35.1336, 129.1030)  # Busan, east of UTM-K's central meridian
    assert frame.grid_convergence_deg == pytest.approx(0.92, abs=0.02)
    # 100 m due north: the raw grid offset leans 1.6 m west; the local frame does not.
    lon, lat, _ = GEOD.fwd(129.1030, 35.1336, 0.0, 100.0)
    e, n = frame.grid.to_grid(lat, lon)
    assert e - frame.origin_easting_m == pytest.approx(-1.61, abs=0.02)
    assert frame.to_ned(lat, lon)[1] == pytest.approx(0.0, abs=1e-3)


def test_local_ned_vectorised():
    frame = LocalNedFrame(35.1336, 129.1030)
    n, e = frame.to_ned(np.array([35.1336, 35.1346]), np.array([129.1030, 129.1030]))
    assert n.shape == (2,)
    assert_allclose(n[0], 0.0, atol=1e-6)
    assert n[1] == pytest.approx(110.9, abs=0.1)


@pytest.mark.parametrize("lat, lon", [(91.0, 0.0), (float("nan"), 10.0), (10.0, float("inf"))])
def test_bad_coordinates_raise(lat, lon):
    with pytest.raises(GeodesyError):
        LocalNedFrame(lat, lon)


def test_bad_projection_name_raises():
    with pytest.raises(GeodesyError, match="projection"):
        LocalNedFrame(35.0, 129.0, projection="mercator")  # type: ignore[arg-type]


def test_a_point_off_the_globe_is_not_finite_and_warns_nothing() -> None:
    import warnings

    from companion.frames import LocalNedFrame

    frame = LocalNedFrame(35.135, 129.145)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for lat in (95.0, float("inf"), float("nan")):
            n, e = frame.to_ned(lat, 129.0)
            assert not (math.isfinite(n) and math.isfinite(e))
