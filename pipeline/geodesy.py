"""All geodesy of farmmap, in one module (docs/design.md, "Frames and conventions").

Two libraries, each used for what it is the reference for:

- GeographicLib (Karney 2013, "Algorithms for geodesics", J. Geodesy 87:43-55):
  geodesic distances, azimuths and polygon areas on the WGS84 ellipsoid.
- PROJ through pyproj: WGS84 <-> field ENU by PROJ's topocentric conversion
  (geodetic -> geocentric -> topocentric pipeline), and WGS84 <-> UTM
  (EPSG 326xx/327xx, the Krueger series of PROJ's ``utm``), and the UTM grid
  convergence from ``Proj.get_factors``.

Heights are ellipsoidal (WGS84) throughout. GeographicLib distances lie on the
ellipsoid (h = 0); ENU distances are in 3D at the points' heights, so at field
altitude h they are longer by about h / R (46 ppm at 290 m).
"""

from __future__ import annotations

from functools import cached_property

import numpy as np
from geographiclib.geodesic import Geodesic
from numpy.typing import ArrayLike, NDArray
from pyproj import Proj, Transformer
from pyproj.enums import TransformDirection
from pyproj.exceptions import ProjError

from pipeline.errors import GeodesyError

WGS84: Geodesic = Geodesic.WGS84
M2_PER_HECTARE: float = 10_000.0
M2_PER_ACRE: float = 4046.8564224  # international acre: 4840 yd^2, 1 yd = 0.9144 m
UTM_MAX_LAT_DEG: float = 84.0  # UTM's northern limit (UPS beyond)
UTM_MIN_LAT_DEG: float = -80.0  # UTM's southern limit (UPS beyond)

Arrays3 = tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]


def _as_float(x: ArrayLike, what: str) -> NDArray[np.float64]:
    try:
        a = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise GeodesyError(f"{what}: not numeric ({exc})") from exc
    if not np.all(np.isfinite(a)):
        raise GeodesyError(f"{what}: contains NaN or infinity")
    return a


def _broadcast(what: str, *arrays: NDArray[np.float64]) -> list[NDArray[np.float64]]:
    try:
        return [np.array(a, dtype=np.float64) for a in np.broadcast_arrays(*arrays)]
    except ValueError as exc:
        shapes = ", ".join(str(a.shape) for a in arrays)
        raise GeodesyError(f"{what}: array shapes {shapes} do not match") from exc


def _lat_lon(lat: ArrayLike, lon: ArrayLike, what: str) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Validated float64 latitude and longitude arrays (degrees), broadcast together."""
    la, lo = _as_float(lat, f"{what} latitude"), _as_float(lon, f"{what} longitude")
    if np.any(np.abs(la) > 90.0):
        bad = la[np.abs(la) > 90.0].flat[0]
        raise GeodesyError(f"{what}: latitude {bad} deg is outside [-90, 90]")
    if np.any(np.abs(lo) > 180.0):
        bad = lo[np.abs(lo) > 180.0].flat[0]
        raise GeodesyError(f"{what}: longitude {bad} deg is outside [-180, 180]")
    la, lo = _broadcast(what, la, lo)
    return la, lo


def utm_epsg_for(lat_deg: float, lon_deg: float) -> int:
    """EPSG code of the standard UTM zone holding a point: 326zz north, 327zz south.

    Zones are the regular 6-degree strips, zone = floor((lon + 180) / 6) + 1
    (lon = 180 goes to zone 60); the Norway (32V) and Svalbard (31X-37X)
    exceptions are deliberately not applied, so a field always lies in its
    strip's zone. The equator belongs to the north. Raises GeodesyError where
    UTM is undefined (beyond 84 N or 80 S: UPS territory).
    """
    la, lo = _lat_lon(lat_deg, lon_deg, "utm_epsg_for")
    lat, lon = float(la), float(lo)
    if not UTM_MIN_LAT_DEG <= lat <= UTM_MAX_LAT_DEG:
        raise GeodesyError(
            f"utm_epsg_for: latitude {lat} deg is outside UTM's range [-80, 84] (polar: UPS, not supported)"
        )
    zone = min(int(np.floor((lon + 180.0) / 6.0)) + 1, 60)
    return (32600 if lat >= 0.0 else 32700) + zone


class LocalFrame:
    """Field ENU frame (metres east, north, up) at a WGS84 origin.

    Follows PROJ's topocentric conversion: ``+proj=cart`` (geodetic -> ECEF)
    then ``+proj=topocentric`` at the origin, run by a pyproj Transformer that
    is built once per frame (the UTM one once, on first use). UTM is the
    standard zone of the origin (utm_epsg_for) for every point of the field.
    """

    def __init__(self, lat0_deg: float, lon0_deg: float, alt0_m: float) -> None:
        la, lo = _lat_lon(lat0_deg, lon0_deg, "LocalFrame origin")
        self.lat0: float = float(la)
        self.lon0: float = float(lo)
        self.alt0: float = float(_as_float(alt0_m, "LocalFrame origin altitude"))
        self._enu = Transformer.from_pipeline(
            "+proj=pipeline +step +proj=cart +ellps=WGS84 "
            f"+step +proj=topocentric +ellps=WGS84 +lat_0={self.lat0!r} +lon_0={self.lon0!r} +h_0={self.alt0!r}"
        )

    def __repr__(self) -> str:
        return f"LocalFrame(lat0_deg={self.lat0}, lon0_deg={self.lon0}, alt0_m={self.alt0})"

    @property
    def utm_epsg(self) -> int:
        """EPSG code of the origin's UTM zone (GeodesyError beyond 84 N / 80 S)."""
        return utm_epsg_for(self.lat0, self.lon0)

    @cached_property
    def _utm(self) -> Transformer:
        # WGS84 (lon, lat) -> UTM (E, N); the ellipsoidal height passes through.
        return Transformer.from_crs("EPSG:4326", f"EPSG:{self.utm_epsg}", always_xy=True)

    @staticmethod
    def _run(t: Transformer, xyz: list[NDArray[np.float64]], inverse: bool, what: str) -> Arrays3:
        shape = xyz[0].shape
        direction = TransformDirection.INVERSE if inverse else TransformDirection.FORWARD
        try:
            out = t.transform(*(a.ravel() for a in xyz), direction=direction, errcheck=True)
        except ProjError as exc:
            raise GeodesyError(f"{what}: PROJ could not transform ({exc})") from exc
        a, b, c = (np.asarray(o, dtype=np.float64).reshape(shape) for o in out)
        return a, b, c

    def to_enu(self, lat: ArrayLike, lon: ArrayLike, alt: ArrayLike) -> Arrays3:
        """WGS84 (deg, deg, ellipsoidal m) -> ENU (m); inputs broadcast, outputs share their shape."""
        la, lo = _lat_lon(lat, lon, "to_enu")
        la, lo, h = _broadcast("to_enu", la, lo, _as_float(alt, "to_enu altitude"))
        return self._run(self._enu, [lo, la, h], False, "to_enu")

    def to_geodetic(self, e: ArrayLike, n: ArrayLike, u: ArrayLike) -> Arrays3:
        """ENU (m) -> WGS84 (lat deg, lon deg, ellipsoidal height m); inverse of to_enu."""
        xyz = _broadcast("to_geodetic", *(_as_float(v, f"to_geodetic {k}") for v, k in zip((e, n, u), "enu")))
        lon, lat, h = self._run(self._enu, xyz, True, "to_geodetic")
        return lat, lon, h

    def enu_to_utm(self, e: ArrayLike, n: ArrayLike, u: ArrayLike) -> Arrays3:
        """ENU (m) -> (easting, northing, ellipsoidal height) in m in EPSG ``utm_epsg``."""
        lat, lon, h = self.to_geodetic(e, n, u)
        return self._run(self._utm, [lon, lat, h], False, "enu_to_utm")

    def utm_to_enu(self, easting: ArrayLike, northing: ArrayLike, h: ArrayLike) -> Arrays3:
        """(easting, northing, ellipsoidal height) in EPSG ``utm_epsg`` -> ENU (m)."""
        names = ("easting", "northing", "height")
        values = (easting, northing, h)
        xyz = _broadcast("utm_to_enu", *(_as_float(v, f"utm_to_enu {k}") for v, k in zip(values, names)))
        lon, lat, hh = self._run(self._utm, xyz, True, "utm_to_enu")
        return self.to_enu(lat, lon, hh)

    def grid_convergence_deg(self) -> float:
        """Meridian convergence gamma at the origin, degrees (pyproj ``Proj.get_factors``).

        Sign as in PROJ and GeographicLib (GeoConvert -c): gamma is the bearing of
        UTM grid north measured clockwise from true north, about
        (lon - lon_central) * sin(lat); positive east of the central meridian in
        the north. So a direction with true azimuth alpha (ENU: atan2(e, n)) has
        grid bearing alpha - gamma, and ENU axes turn into UTM axes by rotating
        the ENU grid counterclockwise by gamma (E_utm ~ k (e cos g - n sin g),
        N_utm ~ k (e sin g + n cos g), k the point scale).
        """
        factors = Proj(f"EPSG:{self.utm_epsg}").get_factors(self.lon0, self.lat0, errcheck=True)
        return float(factors.meridian_convergence)


def _inverse(
    lat1: ArrayLike, lon1: ArrayLike, lat2: ArrayLike, lon2: ArrayLike, key: str, what: str
) -> NDArray[np.float64] | float:
    la1, lo1 = _lat_lon(lat1, lon1, f"{what} point 1")
    la2, lo2 = _lat_lon(lat2, lon2, f"{what} point 2")
    a1, o1, a2, o2 = _broadcast(what, la1, lo1, la2, lo2)
    mask = Geodesic.DISTANCE if key == "s12" else Geodesic.AZIMUTH
    out = np.array(
        [WGS84.Inverse(p, q, r, s, mask)[key] for p, q, r, s in zip(a1.flat, o1.flat, a2.flat, o2.flat)],
        dtype=np.float64,
    ).reshape(a1.shape)
    scalar = all(np.ndim(v) == 0 for v in (lat1, lon1, lat2, lon2))
    return float(out) if scalar else out


def geodesic_distance_m(
    lat1: ArrayLike, lon1: ArrayLike, lat2: ArrayLike, lon2: ArrayLike
) -> NDArray[np.float64] | float:
    """Geodesic length s12 (m) on WGS84, GeographicLib ``Geodesic.Inverse``; broadcasts, float for scalars."""
    return _inverse(lat1, lon1, lat2, lon2, "s12", "geodesic_distance_m")


def geodesic_azimuth_deg(
    lat1: ArrayLike, lon1: ArrayLike, lat2: ArrayLike, lon2: ArrayLike
) -> NDArray[np.float64] | float:
    """Forward azimuth azi1 at point 1, degrees clockwise from true north in (-180, 180] (GeographicLib Inverse)."""
    return _inverse(lat1, lon1, lat2, lon2, "azi1", "geodesic_azimuth_deg")


def _track(lat: ArrayLike, lon: ArrayLike, what: str) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    la, lo = _lat_lon(lat, lon, what)
    if la.ndim != 1:
        raise GeodesyError(f"{what}: expected 1-D latitude/longitude arrays, got shape {la.shape}")
    return la, lo


def _segments_m(la: NDArray[np.float64], lo: NDArray[np.float64]) -> NDArray[np.float64]:
    if la.size < 2:
        return np.zeros(0, dtype=np.float64)
    return np.asarray(geodesic_distance_m(la[:-1], lo[:-1], la[1:], lo[1:]), dtype=np.float64)  # (N-1,)


def path_length_m(lat: NDArray[np.float64], lon: NDArray[np.float64]) -> float:
    """Sum of the geodesic lengths of consecutive segments of a (N,) track (GeographicLib); 0 for N < 2."""
    la, lo = _track(lat, lon, "path_length_m")
    return float(np.sum(_segments_m(la, lo)))


def segment_speeds_mps(
    t: NDArray[np.float64], lat: NDArray[np.float64], lon: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Speeds (N-1,) in m/s: geodesic segment length (GeographicLib) / dt; dt <= 0 gives inf."""
    la, lo = _track(lat, lon, "segment_speeds_mps")
    tt = _as_float(t, "segment_speeds_mps time")
    if tt.shape != la.shape:
        raise GeodesyError(f"segment_speeds_mps: time shape {tt.shape} does not match track shape {la.shape}")
    dist = _segments_m(la, lo)  # (N-1,)
    dt = np.diff(tt)  # (N-1,)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(dt > 0.0, dist / np.where(dt > 0.0, dt, 1.0), np.inf)


def polygon_area_m2(lat: NDArray[np.float64], lon: NDArray[np.float64]) -> float:
    """Area (m^2, >= 0) of a geodesic polygon, GeographicLib ``PolygonArea``.

    The ring (N,) may be open or closed (last vertex equal to the first); either
    winding gives the same positive area. Needs at least 3 distinct vertices.
    """
    la, lo = _track(lat, lon, "polygon_area_m2")
    if la.size >= 2 and la[0] == la[-1] and lo[0] == lo[-1]:
        la, lo = la[:-1], lo[:-1]
    if la.size < 3:
        raise GeodesyError(f"polygon_area_m2: a polygon needs at least 3 vertices, got {la.size}")
    poly = WGS84.Polygon()
    for p, q in zip(la, lo):
        poly.AddPoint(float(p), float(q))
    _, _, area = poly.Compute(False, True)  # signed: a clockwise ring is negative, not (earth - A)
    return abs(float(area))


def area_hectares(lat: NDArray[np.float64], lon: NDArray[np.float64]) -> float:
    """Geodesic polygon area (polygon_area_m2) in hectares."""
    return polygon_area_m2(lat, lon) / M2_PER_HECTARE


def area_acres(lat: NDArray[np.float64], lon: NDArray[np.float64]) -> float:
    """Geodesic polygon area (polygon_area_m2) in international acres."""
    return polygon_area_m2(lat, lon) / M2_PER_ACRE
