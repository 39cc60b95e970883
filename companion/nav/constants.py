"""WGS84 constants, the Earth rate and normal gravity: the one source of physical constants.

Everything else in the project (estimator, simulator, tests) imports these numbers from here.
"""

from __future__ import annotations

import math

import numpy as np

# WGS84 defining parameters (NIMA TR8350.2, table 3.1).
WGS84_A_M = 6378137.0
WGS84_F = 1.0 / 298.257223563
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)  # first eccentricity squared, 0.00669437999013
WGS84_E = math.sqrt(WGS84_E2)
WGS84_B_M = WGS84_A_M * (1.0 - WGS84_F)

# Earth rotation rate (WGS84), rad/s: 15.04107 deg/h.
EARTH_RATE_RAD_S = 7.292115e-5

# Somigliana normal gravity (NIMA TR8350.2 eq. 4-1): gamma_e at the equator and k.
GAMMA_E_M_S2 = 9.7803253359
SOMIGLIANA_K = 0.00193185265241
# Free-air gradient of normal gravity, (m/s^2)/m (docs/physics.md, first-order in height).
GRAVITY_HEIGHT_GRADIENT_S2 = 3.086e-6

DEG = math.pi / 180.0
DEG_PER_H_TO_RAD_S = DEG / 3600.0
ARCMIN = DEG / 60.0
ARCSEC = DEG / 3600.0
STANDARD_GRAVITY_M_S2 = 9.80665  # for milli-g and micro-g units only


def normal_gravity_m_s2(lat_rad: float | np.ndarray, height_m: float | np.ndarray = 0.0):
    """Magnitude of WGS84 normal gravity, m/s^2, at geodetic latitude ``lat_rad`` and ``height_m``.

    Somigliana's closed formula on the ellipsoid (NIMA TR8350.2 eq. 4-1) less the first-order
    free-air term 3.086e-6 (m/s^2)/m; good to about 1e-6 m/s^2 below 10 km.
    """
    s2 = np.sin(lat_rad) ** 2
    gamma0 = GAMMA_E_M_S2 * (1.0 + SOMIGLIANA_K * s2) / np.sqrt(1.0 - WGS84_E2 * s2)
    return gamma0 - GRAVITY_HEIGHT_GRADIENT_S2 * np.asarray(height_m, dtype=float)


def earth_rate_ned_rad_s(lat_rad: float) -> np.ndarray:
    """Earth-rate vector in the local NED frame, rad/s: Omega (cos phi, 0, -sin phi)."""
    return EARTH_RATE_RAD_S * np.array([math.cos(lat_rad), 0.0, -math.sin(lat_rad)])


def specific_force_ned_m_s2(lat_rad: float, height_m: float = 0.0) -> np.ndarray:
    """Specific force measured at rest, NED, m/s^2: it points up, (0, 0, -g)."""
    return np.array([0.0, 0.0, -float(normal_gravity_m_s2(lat_rad, height_m))])


def radii_of_curvature_m(lat_rad: float) -> tuple[float, float]:
    """Meridian M and prime-vertical N radii of curvature of WGS84 (Groves eq. 2.105-2.106)."""
    s2 = math.sin(lat_rad) ** 2
    w = 1.0 - WGS84_E2 * s2
    return WGS84_A_M * (1.0 - WGS84_E2) / w**1.5, WGS84_A_M / math.sqrt(w)
