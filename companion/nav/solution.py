"""A complete fix from the two mean vectors and a sighted landmark, with its first-order covariance.

State y = (lat, lon, heading, roll, pitch) in rad; the covariance is J C J^T (first-order
propagation, e.g. Groves, Principles of GNSS, Inertial and Multisensor Navigation, 2nd ed.,
App. B) through the same functions that compute the fix, so the latitude-heading correlation
(both come from one gyro vector) is kept and reaches the longitude.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from companion.nav._check import covariance, finite, latitude_rad, vector3
from companion.nav.alignment import gyrocompass, latitude
from companion.nav.constants import radii_of_curvature_m
from companion.nav.longitude import DEFAULT_MAX_RANGE_M, IllConditionedError, solve_longitude

STATE = ("lat", "lon", "heading", "roll", "pitch")
CURVATURE_K = 4.0  # radial 1-sigma of a line's curvature over the ellipse, in r s^2 (curvature_noise_m2)


class Landmark(NamedTuple):
    """A landmark of known position and the direction in which it was sighted from the vehicle.

    ``bearing_rad`` is measured clockwise from the vehicle's heading (the body x axis projected on
    the horizontal plane), so its true azimuth is heading + bearing.
    """

    name: str
    lat_rad: float
    lon_rad: float
    bearing_rad: float
    sigma_bearing_rad: float
    max_range_m: float = DEFAULT_MAX_RANGE_M  # it cannot be farther (visual range)
    alt_m: float | None = None  # its height AMSL (m): with a range, for the horizontal distance
    range_m: float | None = None  # laser (slant) range to the landmark's point, m (fusion only)
    sigma_range_m: float | None = None  # its 1-sigma, m (with range_m, never alone)


class Ellipse(NamedTuple):
    """1-sigma horizontal error ellipse: semi-axes (m) and the major axis' azimuth (rad, [0, pi))."""

    major_m: float
    minor_m: float
    azimuth_rad: float


class FixSolution(NamedTuple):
    lat_rad: float
    lon_rad: float  # nan without a usable landmark
    heading_rad: float
    roll_rad: float
    pitch_rad: float
    cov: np.ndarray  # 5x5 over STATE, rad^2; lon row/column nan without a landmark
    sigma_north_m: float
    sigma_east_m: float  # nan without a landmark
    corr_north_east: float  # nan without a landmark
    ellipse: Ellipse | None
    landmark: str | None
    azimuth_rad: float  # true azimuth of the chosen landmark, nan without one
    problems: tuple[str, ...]  # why a landmark could not give a longitude, in words

    def sigma(self, name: str) -> float:
        i = STATE.index(name)
        return math.sqrt(self.cov[i, i]) if math.isfinite(self.cov[i, i]) else math.nan


def _wrap_pi(x):
    return (x + np.pi) % (2.0 * np.pi) - np.pi


def _attitude_state(x: np.ndarray, lat_method: str) -> np.ndarray:
    w, f = x[:3], x[3:]
    att = gyrocompass(w, f)
    return np.array([latitude(w, f, lat_method), att.heading_rad, att.roll_rad, att.pitch_rad])


def attitude_jacobian(omega_b_rad_s, f_b_m_s2, lat_method: str = "atan2") -> np.ndarray:
    """d(lat, heading, roll, pitch)/d(omega_b, f_b): 4x6, central differences (relative step 1e-6).

    The functions are smooth away from the poles; the step keeps truncation (~1e-12) and
    round-off (~1e-10) far below any covariance that matters.
    """
    x0 = np.concatenate([vector3("omega_b_rad_s", omega_b_rad_s), vector3("f_b_m_s2", f_b_m_s2)])
    steps = np.concatenate(
        [np.full(3, 1e-6 * np.linalg.norm(x0[:3])), np.full(3, 1e-6 * np.linalg.norm(x0[3:]))]
    )
    jac = np.empty((4, 6))
    for j in range(6):
        dx = np.zeros(6)
        dx[j] = steps[j]
        diff = _attitude_state(x0 + dx, lat_method) - _attitude_state(x0 - dx, lat_method)
        diff[1] = _wrap_pi(diff[1])  # heading wraps at 2 pi
        jac[:, j] = diff / (2.0 * steps[j])
    return jac


def with_position_noise(sol: FixSolution, cov_ne_m2: np.ndarray) -> FixSolution:
    """The solution with an independent horizontal position error (north, east, m^2) added to its
    covariance: sigmas, correlation and ellipse recomputed."""
    to_rad = np.linalg.inv(_metres_per_rad(sol.lat_rad))
    cov = sol.cov.copy()
    cov[:2, :2] += to_rad @ cov_ne_m2 @ to_rad
    sn, se, corr, ell = horizontal_metres(sol.lat_rad, cov[:2, :2])
    return sol._replace(cov=cov, sigma_north_m=sn, sigma_east_m=se, corr_north_east=corr, ellipse=ell)


def _metres_per_rad(lat_rad: float) -> np.ndarray:
    """diag(M, N cos lat): (lat, lon) in rad -> (north, east) in m near lat_rad."""
    m, n = radii_of_curvature_m(lat_rad)
    return np.diag([m, n * math.cos(lat_rad)])


def _local_ne_m(sol: FixSolution, landmarks: Sequence[Landmark]) -> tuple[np.ndarray, list]:
    """The fix's (north, east) covariance in m^2, and each landmark with its (north, east) offset
    from the fix in m (those at a finite, non-zero distance)."""
    scale = _metres_per_rad(sol.lat_rad)
    pos = scale @ sol.cov[:2, :2] @ scale
    out = []
    for lm in landmarks:
        d = scale @ np.array([lm.lat_rad - sol.lat_rad, _wrap_pi(lm.lon_rad - sol.lon_rad)])
        if np.all(np.isfinite(d)) and np.hypot(*d) > 0.0:
            out.append((lm, d))
    return pos, out


def curvature_noise_m2(sol: FixSolution, landmarks: Sequence[Landmark]) -> np.ndarray:
    """What the straight-line (first-order) ellipse leaves out where the fix is uncertain along a
    curved locus: a range circle about a ranged landmark (radius r), or the circle through the
    vehicle and two sighted landmarks on which a common heading error moves their intersection
    (inscribed angle: its circumradius). The linearized fix lies on the locus's tangent; a
    distance L along it puts the truth kappa L^2 / 2 off the tangent (kappa = 1 / radius, the
    most curved locus). With L = u sigma_major, a 1-sigma of K kappa sigma_major^2 across the
    ellipse makes the truth's distance in the fix's sigmas sqrt(u^2 + (u^2 / 2K)^2): K = 4 keeps
    it within 4 for u up to 3.7 (K = 2 let a 3.35-sigma heading error out at 4.36; a tactical
    heading of 3 deg at 4 km: 44 m across against a 2 m laser range, where the truth had lain 14
    of the tangent's sigmas off; a navigation-grade fix: millimetres). Returns the (north, east)
    covariance to add, along the ellipse's minor axis."""
    pos, pts = _local_ne_m(sol, landmarks)
    kappa = 0.0
    for k, (lm, p) in enumerate(pts):
        if lm.range_m is not None:
            kappa = max(kappa, 1.0 / float(np.hypot(*p)))
        for _, q in pts[k + 1:]:
            cross = abs(float(p[0] * q[1] - p[1] * q[0]))
            if cross > 0.0:  # circumradius of (vehicle, p, q): |p| |q| |p - q| / (2 |p x q|)
                radius = float(np.hypot(*p) * np.hypot(*q) * np.hypot(*(p - q))) / (2.0 * cross)
                kappa = max(kappa, 1.0 / radius)
    vals, vecs = np.linalg.eigh(0.5 * (pos + pos.T))
    if not kappa > 0.0 or not np.all(np.isfinite(vals)):
        return np.zeros((2, 2))
    minor = vecs[:, 0]
    return (CURVATURE_K * kappa * max(float(vals[1]), 0.0)) ** 2 * np.outer(minor, minor)


def too_uncertain_towards(sol: FixSolution, landmarks: Sequence[Landmark], fraction: float) -> str | None:
    """The first landmark towards which the fix is uncertain by more than ``fraction`` of its
    distance, in words (None: none). There the lines of position are far from straight over the
    ellipse and a first-order fix from two or more of them means nothing (one unranged landmark is
    the ray's case: companion.nav.ray bounds it)."""
    pos, pts = _local_ne_m(sol, landmarks)
    for lm, d in pts:
        r = float(np.hypot(*d))
        along = d / r
        s = math.sqrt(max(float(along @ pos @ along), 0.0))
        if not s <= fraction * r:
            return (f"landmark {lm.name!r} is {r / 1e3:.1f} km away and the fix is uncertain by "
                    f"{s / 1e3:.1f} km along the line to it: the lines of position are far from "
                    "straight there, and a straight-line fix cannot be trusted")
    return None


def horizontal_metres(lat_rad: float, cov_lat_lon: np.ndarray) -> tuple[float, float, float, Ellipse]:
    """North/east 1-sigma (m), their correlation and the 1-sigma ellipse from cov of (lat, lon)."""
    scale = _metres_per_rad(lat_rad)
    c = scale @ cov_lat_lon @ scale
    sn, se = math.sqrt(c[0, 0]), math.sqrt(c[1, 1])
    corr = c[0, 1] / (sn * se) if sn > 0 and se > 0 else 0.0
    vals, vecs = np.linalg.eigh(c)
    major = vecs[:, 1]
    az = math.atan2(major[1], major[0]) % math.pi
    return sn, se, corr, Ellipse(math.sqrt(max(vals[1], 0.0)), math.sqrt(max(vals[0], 0.0)), az)


def solve_fix(
    omega_b_rad_s,
    f_b_m_s2,
    cov_omega_rad2_s2,
    cov_f_m2_s4,
    landmarks: Sequence[Landmark] = (),
    *,
    lat_method: str = "atan2",
    lon_method: str = "geodesic",
) -> FixSolution:
    """Latitude, attitude and (with landmarks) longitude, with the full first-order covariance.

    ``cov_omega_rad2_s2``/``cov_f_m2_s4``: 3x3 covariances of the mean vectors' errors (noise and
    residual bias together; they are taken as uncorrelated with each other). With several
    landmarks the one giving the smallest horizontal 1-sigma is used; landmarks whose geometry is
    ill-conditioned are skipped and their reason is returned in ``problems``.
    """
    w = vector3("omega_b_rad_s", omega_b_rad_s)
    f = vector3("f_b_m_s2", f_b_m_s2)
    c_x = np.zeros((7, 7))
    c_x[:3, :3] = covariance("cov_omega_rad2_s2", cov_omega_rad2_s2, 3)
    c_x[3:6, 3:6] = covariance("cov_f_m2_s4", cov_f_m2_s4, 3)

    lat, heading, roll, pitch = _attitude_state(np.concatenate([w, f]), lat_method)
    j_att = attitude_jacobian(w, f, lat_method)

    def assemble(dlon_dlat: float, dlon_daz: float, sigma_b: float):
        jac = np.zeros((5, 7))
        jac[0, :6] = j_att[0]
        jac[2:, :6] = j_att[1:]
        # lon depends on lat and on azimuth = heading + bearing (chain rule)
        jac[1, :6] = dlon_dlat * j_att[0] + dlon_daz * j_att[1]
        jac[1, 6] = dlon_daz
        c_x[6, 6] = sigma_b**2
        return jac @ c_x @ jac.T

    best = None
    problems: list[str] = []
    for lm in landmarks:
        lat0 = latitude_rad(f"landmark {lm.name!r} lat", lm.lat_rad)
        lon0 = finite(f"landmark {lm.name!r} lon", lm.lon_rad)
        bearing = finite(f"landmark {lm.name!r} bearing", lm.bearing_rad)
        sigma_b = finite(f"landmark {lm.name!r} sigma_bearing", lm.sigma_bearing_rad)
        azimuth = float(_wrap_pi(heading + bearing))
        try:
            sol = solve_longitude(lat0, lon0, lat, azimuth, lon_method, lm.max_range_m)
        except IllConditionedError as exc:
            problems.append(f"landmark {lm.name!r}: {exc}")
            continue
        cov = assemble(sol.dlon_dlat, sol.dlon_dazimuth, sigma_b)
        sn, se, corr, ell = horizontal_metres(lat, cov[:2, :2])
        if best is None or ell.major_m < best[1].ellipse.major_m:
            best = (lm, FixSolution(lat, sol.lon_rad, heading, roll, pitch, cov, sn, se, corr, ell,
                                    lm.name, azimuth, ()))
    if best is not None:
        return best[1]._replace(problems=tuple(problems))

    cov = assemble(0.0, 0.0, 0.0)
    cov[1, :] = math.nan
    cov[:, 1] = math.nan
    m, _ = radii_of_curvature_m(lat)
    return FixSolution(lat, math.nan, heading, roll, pitch, cov, m * math.sqrt(cov[0, 0]),
                       math.nan, math.nan, None, None, math.nan, tuple(problems))
