"""Attitude conventions shared by the estimator and the simulator: FRD body, NED navigation.

Euler angles are the aerospace Z-Y-X sequence (yaw psi, then pitch theta, then roll phi),
Titterton & Weston, Strapdown Inertial Navigation Technology, 2nd ed., sec. 3.6.3.
"""

from __future__ import annotations

import numpy as np


def dcm_body_to_ned(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """Direction cosine matrix C_b^n that maps an FRD body vector into NED (T&W eq. 3.47)."""
    cr, sr = np.cos(roll_rad), np.sin(roll_rad)
    cp, sp = np.cos(pitch_rad), np.sin(pitch_rad)
    cy, sy = np.cos(yaw_rad), np.sin(yaw_rad)
    return np.array(
        [
            [cp * cy, -cr * sy + sr * sp * cy, sr * sy + cr * sp * cy],
            [cp * sy, cr * cy + sr * sp * sy, -sr * cy + cr * sp * sy],
            [-sp, sr * cp, cr * cp],
        ]
    )


def euler_from_dcm(c_bn: np.ndarray) -> tuple[float, float, float]:
    """Roll, pitch, yaw (rad) of a body-to-NED DCM; yaw in [0, 2 pi)."""
    roll = float(np.arctan2(c_bn[2, 1], c_bn[2, 2]))
    pitch = float(-np.arcsin(np.clip(c_bn[2, 0], -1.0, 1.0)))
    yaw = float(np.arctan2(c_bn[1, 0], c_bn[0, 0]))
    if yaw < 0.0:
        yaw += 2.0 * np.pi
    # -1e-17 + 2 pi rounds to 2 pi: keep the promise of [0, 2 pi).
    return roll, pitch, 0.0 if yaw >= 2.0 * np.pi else yaw
