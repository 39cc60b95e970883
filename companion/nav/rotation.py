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


def rodrigues(theta: np.ndarray) -> np.ndarray:
    """(m, 3) rotation vectors -> (m, 3, 3) rotation matrices Exp([theta]x): Rodrigues' formula
    (T&W eq. 11.11), its series near zero."""
    a = np.linalg.norm(theta, axis=1)
    small = a < 1e-8
    safe = np.where(small, 1.0, a)
    s = np.where(small, 1.0 - a**2 / 6.0, np.sin(a) / safe)
    c = np.where(small, 0.5 - a**2 / 24.0, (1.0 - np.cos(a)) / safe**2)
    k = np.zeros((theta.shape[0], 3, 3))
    k[:, 0, 1], k[:, 0, 2] = -theta[:, 2], theta[:, 1]
    k[:, 1, 0], k[:, 1, 2] = theta[:, 2], -theta[:, 0]
    k[:, 2, 0], k[:, 2, 1] = -theta[:, 1], theta[:, 0]
    return np.eye(3) + s[:, None, None] * k + c[:, None, None] * (k @ k)
