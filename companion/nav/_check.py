"""Argument checks shared by the nav functions: each error names the argument and its valid range."""

from __future__ import annotations

import math

import numpy as np


def vector3(name: str, value) -> np.ndarray:
    """A finite, non-zero 3-vector as float64, or ValueError naming ``name``."""
    v = np.asarray(value, dtype=float)
    if v.shape != (3,):
        raise ValueError(f"{name} must be a 3-vector, got shape {v.shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError(f"{name} must be finite, got {v.tolist()}")
    if not np.any(v):
        raise ValueError(f"{name} must be non-zero (a zero vector has no direction)")
    return v


def latitude_rad(name: str, value: float, limit_rad: float = math.pi / 2) -> float:
    """A finite latitude within [-limit, limit] rad, or ValueError naming ``name``."""
    x = float(value)
    if not math.isfinite(x) or abs(x) > limit_rad:
        raise ValueError(
            f"{name} must be a finite latitude in [-{limit_rad:.6g}, {limit_rad:.6g}] rad "
            f"([-{math.degrees(limit_rad):.6g}, {math.degrees(limit_rad):.6g}] deg), got {x!r}"
        )
    return x


def finite(name: str, value: float, what: str = "a finite number") -> float:
    x = float(value)
    if not math.isfinite(x):
        raise ValueError(f"{name} must be {what}, got {x!r}")
    return x


def covariance(name: str, value, n: int) -> np.ndarray:
    """A finite, symmetric, positive semi-definite n x n matrix, or ValueError naming ``name``."""
    c = np.asarray(value, dtype=float)
    if c.shape != (n, n):
        raise ValueError(f"{name} must be a {n}x{n} covariance matrix, got shape {c.shape}")
    if not np.all(np.isfinite(c)):
        raise ValueError(f"{name} must be finite")
    scale = max(float(np.max(np.abs(c))), 1e-300)
    if not np.allclose(c, c.T, rtol=1e-9, atol=1e-12 * scale):
        raise ValueError(f"{name} must be symmetric")
    if np.min(np.linalg.eigvalsh(c)) < -1e-9 * scale:
        raise ValueError(f"{name} must be positive semi-definite")
    return 0.5 * (c + c.T)
