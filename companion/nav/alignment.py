"""Latitude and attitude from the mean gyro vector and mean specific force of an IMU at rest.

Latitude: the paper's eq. (1)-(4) and the quadrant-safe atan2 form; attitude: analytic
gyrocompassing (double-vector attitude, Titterton & Weston sec. 10.2.1; PSINS dv2atti).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from companion.nav._check import vector3
from companion.nav.constants import EARTH_RATE_RAD_S
from companion.nav.rotation import euler_from_dcm

LATITUDE_METHODS = ("atan2", "arcsin")


class Attitude(NamedTuple):
    """Roll, pitch and true heading (rad) of the FRD body in NED; heading in [0, 2 pi)."""

    roll_rad: float
    pitch_rad: float
    heading_rad: float


def latitude(omega_b_rad_s, f_b_m_s2, method: str = "atan2") -> float:
    """Latitude (rad) from the mean body-frame Earth rate and the mean specific force at rest.

    ``omega_b_rad_s``: mean gyro vector (rad/s), any body frame; ``f_b_m_s2``: mean accelerometer
    vector (m/s^2) in the same frame (at rest it points up). Neither the tilt nor the heading of
    the IMU enters: only the angle between the two vectors does.

    method="atan2" (default): phi = atan2(w.u, |w - (w.u) u|), u = f/|f| (docs/physics.md): vertical
    over horizontal Earth-rate component; cancels a common gyro scale error, never leaves a domain.
    method="arcsin": the paper's eq. (4), phi = arcsin(w.g / (g Omega)) with nominal Omega and the
    measured |f| as g; raises ValueError when noise pushes the ratio outside [-1, 1].
    """
    w = vector3("omega_b_rad_s", omega_b_rad_s)
    f = vector3("f_b_m_s2", f_b_m_s2)
    u = f / np.linalg.norm(f)
    w_up = float(w @ u)  # paper eq. (2): g . Omega in body axes, over |g|
    if method == "atan2":
        w_horizontal = float(np.linalg.norm(w - w_up * u))
        return math.atan2(w_up, w_horizontal)
    if method == "arcsin":
        s = w_up / EARTH_RATE_RAD_S  # paper eq. (3)
        if not -1.0 <= s <= 1.0:
            raise ValueError(
                f"omega_b_rad_s: (w . g)/(g Omega) = {s:.6g} is outside [-1, 1] for the paper's "
                "eq. (4): the gyro reads more than the Earth rate (bias or scale error); "
                "use method='atan2'"
            )
        return math.asin(s)  # paper eq. (4)
    raise ValueError(f"method must be one of {LATITUDE_METHODS}, got {method!r}")


def level_attitude(f_b_m_s2) -> tuple[float, float]:
    """Roll and pitch (rad) from the specific force at rest: f_b = C_nb (0, 0, -g) (T&W eq. 10.2)."""
    f = vector3("f_b_m_s2", f_b_m_s2)
    roll = math.atan2(-f[1], -f[2])
    pitch = math.atan2(f[0], math.hypot(f[1], f[2]))
    return roll, pitch


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b of two 3-vectors: the products and differences of np.cross (same rounding), without
    its axis handling, which costs 40 us a call (the attitude Jacobian makes 26)."""
    a0, a1, a2 = a.tolist()
    b0, b1, b2 = b.tolist()
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def body_to_ned_dcm(omega_b_rad_s, f_b_m_s2) -> np.ndarray:
    """C_b^n from the two vectors at rest: the NED axes resolved in the body frame are its rows.

    d = -f/|f| (down), e = (d x w)/|d x w| (east: only the horizontal Earth rate steers it),
    n = e x d (docs/method.md, "Heading, roll and pitch"). Raises ValueError when w is parallel to
    the vertical (a pole, or a gyro that sees no horizontal Earth rate).
    """
    w = vector3("omega_b_rad_s", omega_b_rad_s)
    f = vector3("f_b_m_s2", f_b_m_s2)
    d = -f / np.linalg.norm(f)
    e = _cross(d, w)
    norm_e = float(np.linalg.norm(e))
    if norm_e <= 1e-12 * float(np.linalg.norm(w)):
        raise ValueError(
            "omega_b_rad_s is parallel to the vertical: no horizontal Earth rate, heading is "
            "undefined (at a pole, or the gyro does not resolve the Earth rate)"
        )
    e /= norm_e
    n = _cross(e, d)
    return np.vstack([n, e, d])


def gyrocompass(omega_b_rad_s, f_b_m_s2) -> Attitude:
    """Analytic gyrocompassing: roll, pitch and true heading (rad) of the FRD body at rest.

    Heading = atan2(e_x, n_x) with the rows of :func:`body_to_ned_dcm`; identical to levelling
    the gyro vector with roll/pitch and taking atan2(-w'_y, w'_x) (docs/physics.md).
    """
    roll, pitch, heading = euler_from_dcm(body_to_ned_dcm(omega_b_rad_s, f_b_m_s2))
    return Attitude(roll, pitch, heading)
