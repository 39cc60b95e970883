"""Longitude from a landmark of known position and its sighted azimuth, given the latitude.

The paper's eq. (7)-(9) (rhumb line on a sphere), the ellipsoidal rhumb line (isometric latitude)
and the WGS84 geodesic line of sight, the default: a sighted azimuth is a geodesic azimuth
(NAVIGATION.md, "Longitude from a sighted landmark"). All angles in radians.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

from geographiclib.geodesic import Geodesic

from companion.nav._check import finite, latitude_rad
from companion.nav.constants import WGS84_E

LONGITUDE_METHODS = ("geodesic", "rhumb_ellipsoid", "rhumb", "rhumb_approx", "rhumb_mean")

# Within this of +-90 deg the bearing line runs along the latitude parallel: the intersection
# is lost (NAVIGATION.md). 0.5 deg: the point already slides 115 m per metre of latitude error.
MIN_ABS_COS_AZIMUTH = math.sin(math.radians(0.5))
# Beyond this latitude the meridians converge too fast for a bearing-line intersection.
MAX_ABS_LAT_RAD = math.radians(89.5)

_GEOD = Geodesic.WGS84
_AZIMUTH_TOL_RAD = 1e-13


class IllConditionedError(ValueError):
    """The longitude problem has no well-defined answer for these inputs (caller must see it)."""


class LongitudeSolution(NamedTuple):
    """Longitude (rad) and its first-order sensitivities to latitude and azimuth errors."""

    lon_rad: float
    dlon_dlat: float
    dlon_dazimuth: float


def _check(lat0: float, lat: float, azimuth: float) -> tuple[float, float, float]:
    lat0 = latitude_rad("lat0", lat0)
    lat = latitude_rad("lat", lat)
    azimuth = finite("azimuth", azimuth, "a finite azimuth in rad")
    if abs(math.cos(azimuth)) < MIN_ABS_COS_AZIMUTH:
        raise IllConditionedError(
            f"landmark azimuth {math.degrees(azimuth):.2f} deg is within "
            f"{math.degrees(math.asin(MIN_ABS_COS_AZIMUTH)):.1f} deg of +-90 deg: the bearing line "
            "runs along the latitude parallel and longitude is ill-conditioned"
        )
    for name, value in (("lat0", lat0), ("lat", lat)):
        if abs(value) > MAX_ABS_LAT_RAD:
            raise IllConditionedError(
                f"{name} = {math.degrees(value):.3f} deg is within "
                f"{90 - math.degrees(MAX_ABS_LAT_RAD):.1f} deg of a pole: longitude is ill-conditioned"
            )
    return lat0, lat, azimuth


def _mercator(lat: float) -> float:
    """ln tan(pi/4 + phi/2) = atanh(sin phi): the spherical isometric latitude (paper eq. 7)."""
    return math.atanh(math.sin(lat))


def isometric_latitude(lat: float) -> float:
    """Ellipsoidal isometric latitude psi = atanh(sin phi) - e atanh(e sin phi) (Snyder eq. 3-7)."""
    s = math.sin(lat)
    return math.atanh(s) - WGS84_E * math.atanh(WGS84_E * s)


def rhumb_longitude(lat0: float, lon0: float, lat: float, azimuth: float) -> float:
    """Paper eq. (7): lambda = lambda0 + tan A ln(tan(pi/4 + phi/2) / tan(pi/4 + phi0/2))."""
    lat0, lat, azimuth = _check(lat0, lat, azimuth)
    lon0 = finite("lon0", lon0)
    return lon0 + math.tan(azimuth) * (_mercator(lat) - _mercator(lat0))


def rhumb_longitude_approx(lat0: float, lon0: float, lat: float, azimuth: float) -> float:
    """Paper eq. (8): lambda ~ lambda0 + tan A * 2 sin((phi - phi0)/2) / cos((phi + phi0)/2)."""
    lat0, lat, azimuth = _check(lat0, lat, azimuth)
    lon0 = finite("lon0", lon0)
    return lon0 + math.tan(azimuth) * 2.0 * math.sin((lat - lat0) / 2) / math.cos((lat + lat0) / 2)


def rhumb_longitude_mean(lat0: float, lon0: float, lat: float, azimuth: float) -> float:
    """Paper eq. (9), dead-reckoning mean-value form: dlambda = tan A dphi / cos(phi_m)."""
    lat0, lat, azimuth = _check(lat0, lat, azimuth)
    lon0 = finite("lon0", lon0)
    return lon0 + math.tan(azimuth) * (lat - lat0) / math.cos((lat + lat0) / 2)


def rhumb_longitude_ellipsoid(lat0: float, lon0: float, lat: float, azimuth: float) -> float:
    """Rhumb line on the WGS84 ellipsoid: dlambda = tan A (psi - psi0), psi isometric latitude."""
    lat0, lat, azimuth = _check(lat0, lat, azimuth)
    lon0 = finite("lon0", lon0)
    return lon0 + math.tan(azimuth) * (isometric_latitude(lat) - isometric_latitude(lat0))


def longitude_error(lat0: float, lat: float, azimuth: float, d_azimuth: float, d_lat: float) -> float:
    """Paper eq. (11): first-order error of eq. (10) for errors d_azimuth and d_lat (all rad).

    d(dlambda) = ln(tan(pi/4 + phi/2)/tan(pi/4 + phi0/2)) / cos^2 A * dA + tan A / cos phi * dphi
    """
    lat0, lat, azimuth = _check(lat0, lat, azimuth)
    d_azimuth = finite("d_azimuth", d_azimuth)
    d_lat = finite("d_lat", d_lat)
    ln_ratio = _mercator(lat) - _mercator(lat0)
    return ln_ratio / math.cos(azimuth) ** 2 * d_azimuth + math.tan(azimuth) / math.cos(lat) * d_lat


def _azimuth_to_landmark(lat: float, lon: float, lat0: float, lon0: float) -> float:
    """Geodesic azimuth (rad) at the vehicle (lat, lon) of the line to the landmark."""
    g = _GEOD.Inverse(
        math.degrees(lat), math.degrees(lon), math.degrees(lat0), math.degrees(lon0),
        Geodesic.AZIMUTH,
    )
    return math.radians(g["azi1"])


def _wrap_pi(x: float) -> float:
    return (x + math.pi) % (2.0 * math.pi) - math.pi


def geodesic_longitude(lat0: float, lon0: float, lat: float, azimuth: float) -> float:
    """Longitude (rad) of the point at ``lat`` whose WGS84 geodesic to the landmark (lat0, lon0)
    leaves with azimuth ``azimuth`` (clockwise from true north): the line-of-sight solution.

    A 1-D root find on geographiclib's Inverse azi1, started from the ellipsoidal rhumb line.
    Raises IllConditionedError when the bearing line does not cross the parallel cleanly.
    """
    return _geodesic_solve(lat0, lon0, lat, azimuth).lon_rad


def _geodesic_solve(lat0: float, lon0: float, lat: float, azimuth: float) -> LongitudeSolution:
    lat0, lat, azimuth = _check(lat0, lat, azimuth)
    lon0 = finite("lon0", lon0)
    if abs(lat - lat0) < 1e-9:  # 6 mm: the bearing line meets this parallel at the landmark itself
        raise IllConditionedError(
            "lat equals the landmark's latitude: the bearing line meets that parallel only at the "
            "landmark itself, so the longitude is undetermined"
        )

    def residual(lon: float) -> float:
        return _wrap_pi(_azimuth_to_landmark(lat, lon, lat0, lon0) - azimuth)

    lon = rhumb_longitude_ellipsoid(lat0, lon0, lat, azimuth)
    h = 1e-7
    for _ in range(40):
        r = residual(lon)
        if abs(r) < _AZIMUTH_TOL_RAD:
            break
        slope = (residual(lon + h) - residual(lon - h)) / (2 * h)
        if slope == 0.0 or not math.isfinite(slope):
            break
        step = -r / slope
        # Never jump more than 0.2 rad (~1,000 km of longitude) in one Newton step.
        lon += max(-0.2, min(0.2, step))
    else:
        r = residual(lon)
    if abs(residual(lon)) > 1e-10:
        raise IllConditionedError(
            f"no geodesic from latitude {math.degrees(lat):.4f} deg reaches the landmark with "
            f"azimuth {math.degrees(azimuth):.4f} deg"
        )
    # Implicit-function derivatives of G(lat, lon) = azi1 - A = 0 (first order).
    g_lon = (residual(lon + h) - residual(lon - h)) / (2 * h)
    g_lat = (
        _wrap_pi(_azimuth_to_landmark(lat + h, lon, lat0, lon0) - azimuth)
        - _wrap_pi(_azimuth_to_landmark(lat - h, lon, lat0, lon0) - azimuth)
    ) / (2 * h)
    return LongitudeSolution(_wrap_pi(lon), -g_lat / g_lon, 1.0 / g_lon)


def _numeric_solution(fn: Callable[[float, float, float, float], float]):
    def solve(lat0: float, lon0: float, lat: float, azimuth: float) -> LongitudeSolution:
        lon = fn(lat0, lon0, lat, azimuth)
        h = 1e-7
        dlat = (fn(lat0, lon0, lat + h, azimuth) - fn(lat0, lon0, lat - h, azimuth)) / (2 * h)
        daz = (fn(lat0, lon0, lat, azimuth + h) - fn(lat0, lon0, lat, azimuth - h)) / (2 * h)
        return LongitudeSolution(_wrap_pi(lon), dlat, daz)

    return solve


_SOLVERS = {
    "geodesic": _geodesic_solve,
    "rhumb_ellipsoid": _numeric_solution(rhumb_longitude_ellipsoid),
    "rhumb": _numeric_solution(rhumb_longitude),
    "rhumb_approx": _numeric_solution(rhumb_longitude_approx),
    "rhumb_mean": _numeric_solution(rhumb_longitude_mean),
}


def solve_longitude(
    lat0: float, lon0: float, lat: float, azimuth: float, method: str = "geodesic"
) -> LongitudeSolution:
    """Longitude by ``method`` (one of LONGITUDE_METHODS) with d lon/d lat and d lon/d azimuth."""
    try:
        solver = _SOLVERS[method]
    except KeyError:
        raise ValueError(f"method must be one of {LONGITUDE_METHODS}, got {method!r}") from None
    return solver(lat0, lon0, lat, azimuth)
