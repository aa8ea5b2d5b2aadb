"""Tests of pipeline.geodesy against published values, and PROJ against GeographicLib.

References (all WGS84):
- [GL-py] GeographicLib Python/JavaScript docs and the C++ example
  example-Geodesic-small.cpp: JFK (40.6, -73.8) -> LHR (51.6, -0.5),
  s12 = 5551759.400319 m, azi1 = 51.198882845 deg, azi2 = 107.821776735 deg;
  Wellington (-41.32, 174.81) -> Salamanca (40.96, -5.50), s12 = 19959679.267 m;
  Direct from Perth (-32.06, 115.74), azi1 225 deg, 20000 km -> (32.11195529, -63.95925278).
- [GeodSolve] GeodSolve(1) man page, EXAMPLES: JFK 40:38:23N 073:46:44W to
  Changi 01:21:33N 103:59:22E, "GeodSolve -i -: -p 0" -> 003:18:29.9 177:29:09.2 15347628.
- [GeoConvert] GeoConvert(1) man page, EXAMPLES: 38SMB4488 <-> 33.33424 44.40363
  <-> UTM "38n 444500 3688500" (the centre of that 1 km MGRS square).
- [GeoConvert-p9] "echo -31.93980 115.96650 | GeoConvert -u -s -p 9 [-c]" ->
  50s 402314.322464520 6465770.872261507, convergence 0.5467937033262 deg,
  scale 0.999717683177112 (GeoConvert output as quoted in SwiftGeographicLib's tests).
- [Wikipedia] "Universal Transverse Mercator coordinate system": CN Tower
  43 38' 33.24" N, 79 23' 13.7" W -> zone 17T, 630084 m E, 4833438 m N.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from geographiclib.geodesic import Geodesic
from pyproj import Proj

from pipeline.errors import GeodesyError
from pipeline.geodesy import (
    M2_PER_ACRE,
    M2_PER_HECTARE,
    WGS84,
    LocalFrame,
    area_acres,
    area_hectares,
    geodesic_azimuth_deg,
    geodesic_distance_m,
    path_length_m,
    polygon_area_m2,
    segment_speeds_mps,
    utm_epsg_for,
)

DEMO = (43.0607, -89.5315, 290.0)  # configs/fields/demo.yaml origin


def dms(d: float, m: float, s: float) -> float:
    return d + m / 60.0 + s / 3600.0


def direct(lat: float, lon: float, azi: float, s: float) -> tuple[float, float]:
    g = WGS84.Direct(lat, lon, azi, s)
    return g["lat2"], g["lon2"]


def meridian_radius_m(lat_deg: float) -> float:
    """M = a (1 - e^2) / (1 - e^2 sin^2 lat)^1.5, the meridian's radius of curvature."""
    e2 = WGS84.f * (2.0 - WGS84.f)
    return WGS84.a * (1.0 - e2) / (1.0 - e2 * math.sin(math.radians(lat_deg)) ** 2) ** 1.5


# ---------------------------------------------------------------- GeographicLib


def test_wgs84_is_geographiclib_wgs84() -> None:
    assert WGS84 is Geodesic.WGS84
    assert WGS84.a == 6378137.0 and WGS84.f == pytest.approx(1 / 298.257223563, rel=1e-15)


def test_jfk_lhr_published() -> None:  # [GL-py]
    assert geodesic_distance_m(40.6, -73.8, 51.6, -0.5) == pytest.approx(5551759.400319, abs=1e-6)
    assert geodesic_azimuth_deg(40.6, -73.8, 51.6, -0.5) == pytest.approx(51.198882845, abs=1e-9)


def test_wellington_salamanca_published() -> None:  # [GL-py], nearly antipodal
    assert geodesic_distance_m(-41.32, 174.81, 40.96, -5.50) == pytest.approx(19959679.267, abs=1e-3)


def test_jfk_changi_geodsolve_man_page() -> None:  # [GeodSolve], printed to 1 m and 0.1"
    lat1, lon1 = dms(40, 38, 23), -dms(73, 46, 44)
    lat2, lon2 = dms(1, 21, 33), dms(103, 59, 22)
    assert geodesic_distance_m(lat1, lon1, lat2, lon2) == pytest.approx(15347628, abs=0.5)
    assert geodesic_azimuth_deg(lat1, lon1, lat2, lon2) == pytest.approx(dms(3, 18, 29.9), abs=0.05 / 3600)


def test_perth_direct_published_round_trip() -> None:  # [GL-py]
    lat2, lon2 = direct(-32.06, 115.74, 225.0, 20000e3)
    assert (lat2, lon2) == pytest.approx((32.11195529, -63.95925278), abs=5e-9)
    # 20000 km runs past the antipode (arc 180.07 deg), so the shortest geodesic is shorter
    assert 19.9e6 < float(geodesic_distance_m(-32.06, 115.74, lat2, lon2)) < 20000e3
    lat3, lon3 = direct(-32.06, 115.74, 225.0, 10000e3)  # well short of it: Inverse undoes Direct
    assert geodesic_distance_m(-32.06, 115.74, lat3, lon3) == pytest.approx(10000e3, abs=1e-6)
    assert geodesic_azimuth_deg(-32.06, 115.74, lat3, lon3) == pytest.approx(-135.0, abs=1e-9)


def test_vectorised_and_scalar_returns() -> None:
    lat1 = np.array([40.6, -41.32])
    lon1 = np.array([-73.8, 174.81])
    d = geodesic_distance_m(lat1, lon1, np.array([51.6, 40.96]), np.array([-0.5, -5.5]))
    assert isinstance(d, np.ndarray) and d.shape == (2,) and d.dtype == np.float64
    assert d == pytest.approx([5551759.400319, 19959679.267], abs=1e-3)
    # broadcasting a scalar end point against a (2, 2) array
    grid = geodesic_distance_m(np.full((2, 2), 40.6), np.full((2, 2), -73.8), 51.6, -0.5)
    assert isinstance(grid, np.ndarray) and grid.shape == (2, 2)
    assert isinstance(geodesic_distance_m(0.0, 0.0, 0.0, 1.0), float)
    assert geodesic_azimuth_deg(0.0, 0.0, 1.0, 0.0) == pytest.approx(0.0, abs=1e-12)
    assert geodesic_azimuth_deg(0.0, 0.0, 0.0, 1.0) == pytest.approx(90.0, abs=1e-12)


def test_path_length_and_speeds() -> None:
    lat, lon = [43.0], [-89.5]
    for azi in (0.0, 90.0, 180.0):  # 3 legs of 10 m
        p = direct(lat[-1], lon[-1], azi, 10.0)
        lat.append(p[0])
        lon.append(p[1])
    la, lo = np.array(lat), np.array(lon)
    assert path_length_m(la, lo) == pytest.approx(30.0, abs=1e-7)  # GeographicLib: ~15 nm
    assert path_length_m(la[:1], lo[:1]) == 0.0
    t = np.array([0.0, 2.0, 2.0, 1.0])
    v = segment_speeds_mps(t, la, lo)
    assert v.shape == (3,)
    assert v[0] == pytest.approx(5.0, abs=1e-9)
    assert np.isinf(v[1]) and np.isinf(v[2])  # dt == 0 and dt < 0


# ---------------------------------------------------------------- UTM


@pytest.mark.parametrize(
    ("lat", "lon", "epsg"),
    [
        (43.0731, -89.4012, 32616),  # Madison WI
        (52.52, 13.405, 32633),  # Berlin
        (-33.8688, 151.2093, 32756),  # Sydney
        (33.33424, 44.40363, 32638),  # Baghdad [GeoConvert]
        (0.0, -180.0, 32601),
        (-0.1, 180.0, 32760),  # lon 180 belongs to zone 60
        (60.0, 5.0, 32631),  # Bergen: standard strip, no 32V exception (documented)
        (84.0, 0.0, 32631),
        (-80.0, 0.0, 32731),
    ],
)
def test_utm_epsg_for(lat: float, lon: float, epsg: int) -> None:
    assert utm_epsg_for(lat, lon) == epsg


def test_utm_geoconvert_man_page() -> None:  # [GeoConvert]: lat/lon printed to 1e-5 deg (< 1.2 m)
    f = LocalFrame(33.33424, 44.40363, 0.0)
    assert f.utm_epsg == 32638
    e, n, h = f.enu_to_utm(0.0, 0.0, 0.0)
    assert float(e) == pytest.approx(444500.0, abs=1.0)
    assert float(n) == pytest.approx(3688500.0, abs=1.0)
    assert float(h) == pytest.approx(0.0, abs=1e-6)


def test_utm_geoconvert_full_precision_and_convergence() -> None:  # [GeoConvert-p9]
    f = LocalFrame(-31.93980, 115.96650, 10.0)
    assert f.utm_epsg == 32750
    e, n, h = f.enu_to_utm(0.0, 0.0, 0.0)
    assert float(e) == pytest.approx(402314.322464520, abs=1e-6)
    assert float(n) == pytest.approx(6465770.872261507, abs=1e-6)
    assert float(h) == pytest.approx(10.0, abs=1e-6)
    assert f.grid_convergence_deg() == pytest.approx(0.5467937033262, abs=1e-8)


def test_utm_wikipedia_cn_tower() -> None:  # [Wikipedia], printed to whole metres
    f = LocalFrame(dms(43, 38, 33.24), -dms(79, 23, 13.7), 0.0)
    e, n, _ = f.enu_to_utm(0.0, 0.0, 0.0)
    assert f.utm_epsg == 32617
    assert float(e) == pytest.approx(630084.0, abs=1.0)
    assert float(n) == pytest.approx(4833438.0, abs=1.0)


def test_convergence_sign_matches_grid_bearings() -> None:
    """gamma ~ dlon sin(lat), and grid bearing = true azimuth - gamma (what GeoTIFF rotation relies on)."""
    f = LocalFrame(*DEMO)  # zone 16, central meridian -87: west of it, so gamma < 0
    gamma = f.grid_convergence_deg()
    assert gamma == pytest.approx((DEMO[1] + 87.0) * math.sin(math.radians(DEMO[0])), abs=0.01)
    e, n, u = np.array([0.0, 70.0]), np.array([0.0, 40.0]), np.array([0.0, 0.0])
    east, north, _ = f.enu_to_utm(e, n, u)
    true_azi = math.degrees(math.atan2(70.0, 40.0))
    grid_bearing = math.degrees(math.atan2(east[1] - east[0], north[1] - north[0]))
    assert grid_bearing == pytest.approx(true_azi - gamma, abs=1e-5)


def test_utm_round_trip_and_scale() -> None:
    f = LocalFrame(*DEMO)
    e = np.array([[0.0, 35.0], [-120.0, 500.0]])  # (2, 2)
    n = np.array([[0.0, 22.0], [80.0, -300.0]])
    u = np.array([[0.0, 1.5], [-2.0, 3.0]])
    east, north, h = f.enu_to_utm(e, n, u)
    assert east.shape == (2, 2) and east.dtype == np.float64
    back = f.utm_to_enu(east, north, h)
    for got, want in zip(back, (e, n, u)):
        np.testing.assert_allclose(got, want, atol=1e-6)
    # Two points on the ellipsoid: UTM distance / geodesic distance is the point scale k.
    lat2, lon2 = direct(DEMO[0], DEMO[1], 60.0, 500.0)
    (ea, eb), (na, nb), _ = f.enu_to_utm(*f.to_enu(np.array([DEMO[0], lat2]), np.array([DEMO[1], lon2]), 0.0))
    ratio = math.hypot(eb - ea, nb - na) / float(geodesic_distance_m(DEMO[0], DEMO[1], lat2, lon2))
    assert 0.9996 <= ratio <= 1.0004
    # k grows by x / R^2 ~ 5e-9 per metre east here (206 km west of the central
    # meridian), 2e-6 over the line, so compare with k at the line's midpoint.
    mid_lat, mid_lon = direct(DEMO[0], DEMO[1], 60.0, 250.0)
    k = Proj(f"EPSG:{f.utm_epsg}").get_factors(mid_lon, mid_lat).meridional_scale
    assert ratio == pytest.approx(k, abs=1e-8)


# ---------------------------------------------------------------- ENU (PROJ) vs GeographicLib


def test_origin_and_shapes() -> None:
    f = LocalFrame(*DEMO)
    e, n, u = f.to_enu(DEMO[0], DEMO[1], DEMO[2])
    assert e.shape == () and e.dtype == np.float64
    assert (float(e), float(n), float(u)) == pytest.approx((0.0, 0.0, 0.0), abs=1e-9)
    lat, lon, h = f.to_geodetic(np.zeros(3), np.zeros(3), 0.0)
    assert lat.shape == (3,)
    np.testing.assert_allclose(lat, DEMO[0], atol=1e-12)
    np.testing.assert_allclose(lon, DEMO[1], atol=1e-12)
    np.testing.assert_allclose(h, DEMO[2], atol=1e-6)
    assert f.utm_epsg == 32616


def test_meridian_100m_and_1km() -> None:
    """On the ellipsoid (alt 0) a 100 m meridian geodesic is 100 m north in ENU within 1 mm.

    ENU n is a tangent-plane coordinate: n = M sin(s / M) ~ s - s^3 / (6 M^2), 4 um short
    at 1 km, and the point drops below the plane by u ~ -s^2 / (2 M) = -7.9 cm; so at 1 km
    n must match s to 0.1 mm and u the circle's sagitta to 0.1 mm.
    """
    lat0, lon0 = DEMO[0], DEMO[1]
    f = LocalFrame(lat0, lon0, 0.0)
    m = meridian_radius_m(lat0)
    for s, tol in ((100.0, 1e-3), (1000.0, 1e-4)):
        lat, lon = direct(lat0, lon0, 0.0, s)
        e, n, u = f.to_enu(lat, lon, 0.0)
        assert float(e) == pytest.approx(0.0, abs=1e-9)
        assert float(n) == pytest.approx(s, abs=tol)
        assert float(u) == pytest.approx(-(s**2) / (2 * m), abs=1e-4)


def test_height_scales_enu_against_ellipsoid_geodesic() -> None:
    """At field altitude h the same meridian arc is (M + h) / M longer: 4.6 cm per km at 290 m."""
    f = LocalFrame(*DEMO)
    lat, lon = direct(DEMO[0], DEMO[1], 0.0, 1000.0)
    _, n, _ = f.to_enu(lat, lon, DEMO[2])
    m = meridian_radius_m(DEMO[0])
    assert float(n) == pytest.approx(1000.0 * (m + DEMO[2]) / m, abs=1e-4)


@pytest.mark.parametrize("azi", [0.0, 37.0, 90.0, 145.0, -100.0, -30.0])
def test_enu_matches_geodesic_distance_and_azimuth(azi: float) -> None:
    f = LocalFrame(DEMO[0], DEMO[1], 0.0)
    for s, tol in ((100.0, 1e-3), (1000.0, 1e-3)):  # < 1 mm at 100 m, < 1 ppm at 1 km
        lat, lon = direct(DEMO[0], DEMO[1], azi, s)
        e, n, _ = f.to_enu(lat, lon, 0.0)
        s_geo = float(geodesic_distance_m(DEMO[0], DEMO[1], lat, lon))
        assert math.hypot(float(e), float(n)) == pytest.approx(s_geo, abs=tol)
        enu_azi = math.degrees(math.atan2(float(e), float(n)))
        geo_azi = float(geodesic_azimuth_deg(DEMO[0], DEMO[1], lat, lon))
        assert (enu_azi - geo_azi + 180.0) % 360.0 - 180.0 == pytest.approx(0.0, abs=1e-6)


def test_enu_round_trip() -> None:
    f = LocalFrame(*DEMO)
    rng = np.random.default_rng(0)
    e, n, u = rng.uniform(-2000, 2000, (3, 50))  # (50,) each
    lat, lon, h = f.to_geodetic(e, n, u)
    e2, n2, u2 = f.to_enu(lat, lon, h)
    for got, want in ((e2, e), (n2, n), (u2, u)):
        np.testing.assert_allclose(got, want, atol=1e-6)


# ---------------------------------------------------------------- area


def test_one_hectare_square() -> None:
    lat0, lon0 = DEMO[0], DEMO[1]
    p1 = direct(lat0, lon0, 90.0, 100.0)
    p3 = direct(lat0, lon0, 0.0, 100.0)
    p2 = direct(p3[0], p3[1], 90.0, 100.0)
    lat = np.array([lat0, p1[0], p2[0], p3[0]])
    lon = np.array([lon0, p1[1], p2[1], p3[1]])
    a = polygon_area_m2(lat, lon)
    assert a == pytest.approx(10_000.0, abs=1.0)  # edges are 100 m geodesics, not exact right angles
    assert area_hectares(lat, lon) == pytest.approx(1.0, abs=1e-4)
    # closed ring and clockwise ring give the same area
    assert polygon_area_m2(np.append(lat, lat[0]), np.append(lon, lon[0])) == pytest.approx(a, abs=1e-9)
    assert polygon_area_m2(lat[::-1], lon[::-1]) == pytest.approx(a, abs=1e-9)
    # cross-check against PROJ: shoelace area of the same corners in the field's ENU plane
    e, n, _ = LocalFrame(lat0, lon0, 0.0).to_enu(lat, lon, 0.0)
    shoelace = 0.5 * abs(float(np.dot(e, np.roll(n, -1)) - np.dot(n, np.roll(e, -1))))
    assert shoelace == pytest.approx(a, abs=1e-3)


def test_hectares_and_acres() -> None:
    assert M2_PER_HECTARE == 10_000.0
    assert M2_PER_HECTARE / M2_PER_ACRE == pytest.approx(2.4710538, abs=1e-7)  # 1 ha = 2.4710538 ac
    lat = np.array([43.06061, 43.06061, 43.06081, 43.06081])  # demo field boundary
    lon = np.array([-89.53159, -89.53117, -89.53117, -89.53159])
    assert area_acres(lat, lon) == pytest.approx(area_hectares(lat, lon) * 2.4710538, rel=1e-7)
    assert 700.0 < polygon_area_m2(lat, lon) < 800.0  # ~34 m x 22 m


# ---------------------------------------------------------------- errors


@pytest.mark.parametrize(
    "call",
    [
        lambda: utm_epsg_for(91.0, 0.0),
        lambda: utm_epsg_for(0.0, 181.0),
        lambda: utm_epsg_for(float("nan"), 0.0),
        lambda: utm_epsg_for(84.5, 10.0),  # beyond UTM: UPS
        lambda: utm_epsg_for(-80.5, 10.0),
        lambda: LocalFrame(90.0, 0.0, 0.0).utm_epsg,  # pole: ENU is fine, UTM is not
        lambda: LocalFrame(-85.0, 0.0, 0.0).enu_to_utm(0.0, 0.0, 0.0),
        lambda: LocalFrame(95.0, 0.0, 0.0),
        lambda: LocalFrame(0.0, -190.0, 0.0),
        lambda: LocalFrame(0.0, 0.0, float("nan")),
        lambda: LocalFrame(*DEMO).to_enu(np.array([43.0, np.nan]), -89.5, 0.0),
        lambda: LocalFrame(*DEMO).to_enu(np.zeros(2), np.zeros(3), 0.0),
        lambda: LocalFrame(*DEMO).to_geodetic(0.0, float("inf"), 0.0),
        lambda: geodesic_distance_m(0.0, 0.0, -90.5, 0.0),
        lambda: geodesic_azimuth_deg(0.0, float("nan"), 1.0, 1.0),
        lambda: path_length_m(np.zeros(3), np.zeros(2)),
        lambda: segment_speeds_mps(np.zeros(2), np.zeros(3), np.zeros(3)),
        lambda: polygon_area_m2(np.array([0.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])),  # 2 distinct vertices
        lambda: area_hectares(np.array([0.0, 100.0, 1.0]), np.array([0.0, 0.0, 1.0])),
    ],
)
def test_invalid_input_raises_geodesy_error(call) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(GeodesyError):
        call()
