"""Pure navigation math: numpy in, numbers out (radians, SI). Imports neither pymavlink nor zenoh.

The names the README promises: latitude, gyrocompass, rhumb_longitude (paper eq. 7),
rhumb_longitude_approx (eq. 8), longitude_error (eq. 11), geodesic_longitude (line of sight);
solve_fused: one least-squares fix from the gyrocompass and every landmark's bearing and range.
"""

from companion.nav.alignment import (
    LATITUDE_METHODS,
    Attitude,
    body_to_ned_dcm,
    gyrocompass,
    latitude,
    level_attitude,
)
from companion.nav.constants import (
    EARTH_RATE_RAD_S,
    WGS84_A_M,
    WGS84_E2,
    WGS84_F,
    earth_rate_ned_rad_s,
    normal_gravity_m_s2,
    radii_of_curvature_m,
    specific_force_ned_m_s2,
)
from companion.nav.fusion import (
    FusedFix,
    Linearization,
    Residual,
    horizontal_distance_m,
    rest_time_to_sigma_s,
    solve_fused,
)
from companion.nav.longitude import (
    LONGITUDE_METHODS,
    IllConditionedError,
    LongitudeSolution,
    geodesic_longitude,
    isometric_latitude,
    longitude_error,
    rhumb_longitude,
    rhumb_longitude_approx,
    rhumb_longitude_ellipsoid,
    rhumb_longitude_mean,
    solve_longitude,
)
from companion.nav.rotation import dcm_body_to_ned, euler_from_dcm
from companion.nav.solution import (
    STATE,
    Ellipse,
    FixSolution,
    Landmark,
    attitude_jacobian,
    horizontal_metres,
    solve_fix,
)

__all__ = [
    "EARTH_RATE_RAD_S",
    "LATITUDE_METHODS",
    "LONGITUDE_METHODS",
    "STATE",
    "WGS84_A_M",
    "WGS84_E2",
    "WGS84_F",
    "Attitude",
    "Ellipse",
    "FixSolution",
    "FusedFix",
    "IllConditionedError",
    "Landmark",
    "Linearization",
    "LongitudeSolution",
    "Residual",
    "attitude_jacobian",
    "body_to_ned_dcm",
    "dcm_body_to_ned",
    "earth_rate_ned_rad_s",
    "euler_from_dcm",
    "geodesic_longitude",
    "gyrocompass",
    "horizontal_distance_m",
    "horizontal_metres",
    "isometric_latitude",
    "latitude",
    "level_attitude",
    "longitude_error",
    "normal_gravity_m_s2",
    "radii_of_curvature_m",
    "rest_time_to_sigma_s",
    "rhumb_longitude",
    "rhumb_longitude_approx",
    "rhumb_longitude_ellipsoid",
    "rhumb_longitude_mean",
    "solve_fix",
    "solve_fused",
    "solve_longitude",
    "specific_force_ned_m_s2",
]
