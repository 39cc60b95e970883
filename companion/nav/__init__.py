"""Pure navigation math: numpy in, numbers out (radians, SI). Imports neither pymavlink nor zenoh."""

from companion.nav.constants import (
    EARTH_RATE_RAD_S,
    WGS84_A_M,
    WGS84_E2,
    WGS84_F,
    earth_rate_ned_rad_s,
    normal_gravity_m_s2,
    specific_force_ned_m_s2,
)
from companion.nav.rotation import dcm_body_to_ned, euler_from_dcm

__all__ = [
    "EARTH_RATE_RAD_S",
    "WGS84_A_M",
    "WGS84_E2",
    "WGS84_F",
    "dcm_body_to_ned",
    "earth_rate_ned_rad_s",
    "euler_from_dcm",
    "normal_gravity_m_s2",
    "specific_force_ned_m_s2",
]
