"""The motion between two rests by strapdown integration: how far the vehicle turned and where it
went, with the covariance of both, so that a landmark sighted at one rest can be used at the next
(companion.solve.carry) and two rests can be joined for a two-position alignment.

Mechanisation in the local-level NED frame of the first rest, held fixed (Titterton & Weston,
Strapdown Inertial Navigation Technology, 2nd ed., sec. 3.5.3; over a few hundred metres the
transport rate, v/R ~ 2e-6 rad/s at 10 m/s, and the change of gravity are left out):

    C_b^n(t) = Exp(-[omega_ie^n t]x) C_b^n(0) Gamma(t)        the Earth turns the n frame
    Gamma(t): the body rotation the gyro integrates, C_(k+1) = C_k Exp(omega_k dt_k)
    dv/dt = C_b^n f_b + g^n(p) - 2 omega_ie^n x v,   g^n(p) = g (-p_N / R, -p_E / R, 1)

g is |f| of the first rest; gravity turns towards the Earth's centre as the vehicle moves off
(the Schuler feedback: 0.1 m after 150 m and 60 s if left out). It and the Coriolis term are taken
to first order, v = v0 - 2 omega_ie^n x p0 - (g / R) int p0 (v0, p0 integrated without them; the
next terms are (Omega t)^2 and (g / R) t^2 / 12 ~ 1e-5 after 60 s). Integrals are trapezoidal.

Error model, the short-time form of T&W sec. 12.3.1 (the n frame fixed, the attitude error psi
defined by C_computed = (I - [psi]x) C):

    d(dv)/dt = f^n x psi + C b_a,     d(psi)/dt = -C b_g
    psi(0): the first rest levelled itself on its own accelerometers, so its tilt error cancels
    the horizontal accelerometer bias exactly while the body has not turned:
    psi_N = (C b_a)_E / g, psi_E = -(C b_a)_N / g; the heading error psi_D is the rest's own.

The errors enter through their Jacobians, integrated along the recorded motion (so a turn that
exposes the horizontal bias is seen); white noise adds q T^3 / 3 to the position variance, q T to
the velocity's and q T^2 / 2 to their covariance per axis (a Wiener process integrated once and
twice; gyro noise through gravity g^2 q_g T^5 / 20, T^3 / 3, T^4 / 8); scale factors add a share
of the distance and of the angle turned. At the second rest the velocity is zero (a zero-velocity
update): the position is conditioned on it, p | v=0 = p - P_pv P_vv^-1 v, and the chi-square of v
tests whether the motion was followed at all.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from companion.nav.constants import earth_rate_ned_rad_s, radii_of_curvature_m
from companion.nav.rotation import dcm_body_to_ned, rodrigues

BLOCK = 32  # samples per rotation-vector block: as companion.stream.turn (exact about one axis)
# chi-square, 3 degrees of freedom, at 1e-3: the velocity at the second rest must be zero within
# its predicted covariance, or the motion was not followed (a gap, a fill, a saturated sensor)
ZUPT_CHI2_LIMIT = 16.27
# what the discrete integration itself may err by, per metre travelled (1.3 mm after 52 m on the
# simulator's exact kinematics at 200 Hz: tests/test_strapdown.py)
NUMERIC_ERROR_PER_M = 1e-4


class RestAttitude(NamedTuple):
    """Where the motion starts: the first rest's attitude, its 1-sigma, and what it measured."""

    lat_rad: float
    roll_rad: float
    pitch_rad: float
    heading_rad: float
    sigma_heading_rad: float  # inf or nan: unknown (the displacement's direction is then unknown)
    gravity_m_s2: float  # |mean specific force| of the rest: the gravity the accelerometers see


class ImuErrors(NamedTuple):
    """1-sigma sensor errors (the configured datasheet values) and the white-noise densities."""

    gyro_bias_rad_s: float
    accel_bias_m_s2: float
    gyro_scale: float  # relative (1e-6 per ppm)
    accel_scale: float
    gyro_psd_rad2_s: float  # white noise density q_g (rad^2/s^2 per Hz = rad^2/s)
    accel_psd_m2_s3: float  # q_a (m^2/s^4 per Hz)


class Motion(NamedTuple):
    """The motion from the first sample to the last (the second rest), first rest's NED frame."""

    duration_s: float
    displacement_ne_m: np.ndarray  # (2,) north, east, after the zero-velocity update
    cov_displacement_m2: np.ndarray  # (2, 2)
    turn_rad: float  # heading change (second rest's heading - first rest's), (-pi, pi]
    sigma_turn_rad: float
    velocity_end_ned_m_s: np.ndarray  # (3,) what the integration says at the second rest
    zupt_chi2: float  # v^T P_vv^-1 v: above ZUPT_CHI2_LIMIT the motion was not followed

    @property
    def followed(self) -> bool:
        return bool(self.zupt_chi2 <= ZUPT_CHI2_LIMIT)

    @property
    def distance_m(self) -> float:
        return float(np.hypot(*self.displacement_ne_m))


def _skew(v: np.ndarray) -> np.ndarray:
    """(n, 3) -> (n, 3, 3) cross-product matrices [v]x."""
    k = np.zeros((v.shape[0], 3, 3))
    k[:, 0, 1], k[:, 0, 2] = -v[:, 2], v[:, 1]
    k[:, 1, 0], k[:, 1, 2] = v[:, 2], -v[:, 0]
    k[:, 2, 0], k[:, 2, 1] = -v[:, 1], v[:, 0]
    return k


def body_rotations(t_s: np.ndarray, omega_b_rad_s: np.ndarray) -> np.ndarray:
    """Gamma_k, the body attitude at each sample relative to the first, (n, 3, 3): the rotation
    vectors of each BLOCK summed cumulatively and exponentiated (exact for a rotation about one
    axis, as a turn on the ground is; the coning left is of order |theta_block|^3)."""
    n = t_s.shape[0]
    dt = np.diff(t_s)
    theta = np.zeros((n, 3))
    theta[1:] = 0.5 * (omega_b_rad_s[1:] + omega_b_rad_s[:-1]) * dt[:, None]  # trapezoid
    blocks = -(-n // BLOCK)
    pad = np.zeros((blocks * BLOCK, 3))
    pad[:n] = theta
    cum = np.cumsum(pad.reshape(blocks, BLOCK, 3), axis=1)  # within each block
    inner = rodrigues(cum.reshape(-1, 3)).reshape(blocks, BLOCK, 3, 3)
    starts = np.empty((blocks, 3, 3))
    c = np.eye(3)
    for b in range(blocks):  # one product per block
        starts[b] = c
        c = c @ inner[b, -1]
    return np.einsum("bij,bkjl->bkil", starts, inner).reshape(-1, 3, 3)[:n]


def _cumtrapz(y: np.ndarray, dt: np.ndarray) -> np.ndarray:
    """Cumulative trapezoid along axis 0 (y[0] -> 0)."""
    out = np.zeros_like(y)
    shape = (-1,) + (1,) * (y.ndim - 1)
    out[1:] = np.cumsum(0.5 * (y[1:] + y[:-1]) * dt.reshape(shape), axis=0)
    return out


def lost_runs(lost: np.ndarray) -> np.ndarray:
    """The lengths of the runs of True in ``lost`` (1-D bool), in order."""
    edges = np.flatnonzero(np.diff(np.concatenate(([0], np.asarray(lost, dtype=np.int8), [0]))))
    return edges[1::2] - edges[::2]


def roughness_sums(x: np.ndarray, real: np.ndarray) -> tuple[np.ndarray, int]:
    """Per axis, the sum of d_k^2, d_k = x_k - (x_(k-1) + x_(k+1)) / 2 (linear interpolation's
    error), over the samples k of x (n, 3) that arrived with both neighbours; and their count."""
    trio = real[1:-1] & real[:-2] & real[2:]
    with np.errstate(all="ignore"):  # a reading beyond any sensor: inf, and nothing joins on it
        d = (x[1:-1] - 0.5 * (x[:-2] + x[2:]))[trio]
        return np.sum(d * d, axis=0), int(d.shape[0])


def fill_variance(t_s: np.ndarray, x: np.ndarray, real: np.ndarray | None) -> float:
    """The variance (per axis, (x's unit x s)^2) that the samples which did not arrive add to an
    integral of x (n, 3) over t_s, when they were filled (companion.stream.gapfill).

    A fill's error e_k enters the trapezoid integral as dt e_k. Its variance is taken as that of
    linear interpolation from its neighbours, d_k = x_k - (x_(k-1) + x_(k+1)) / 2, measured on the
    real samples whose neighbours arrived too (an AR fill is built to do better; broadband
    vibration, which no model predicts, makes them equal). The fills of one run of m may share
    their error: var(sum of m) <= m^2 var (Cauchy-Schwarz), whatever they share; runs are taken
    as independent. The largest axis serves all three (a bound)."""
    if real is None:
        return 0.0
    real = np.asarray(real, dtype=bool)
    lost = ~real
    if not lost.any():
        return 0.0
    sums, count = roughness_sums(x, real)
    if count < 3:  # nothing to measure the signal's roughness on
        raise ValueError("too few samples arrived in a row to tell what the lost ones missed")
    var_d = float(np.max(sums / count))
    runs = lost_runs(lost)  # lengths of the runs of fills
    period_s = float(np.median(np.diff(t_s)))
    return float(np.sum(runs.astype(float) ** 2)) * period_s**2 * var_d


def integrate_motion(t_s, omega_b_rad_s, f_b_m_s2, start: RestAttitude, errors: ImuErrors,
                     real: np.ndarray | None = None) -> Motion:
    """The motion over the samples (t_s (n,), omega (n, 3), f (n, 3)) that begin at one rest and
    end at the next, with its covariance (module docstring). n >= 2, times increasing. real (n,)
    bool: which samples arrived (None: all); the others are fills, whose errors widen the turn
    (fill_variance)."""
    t = np.asarray(t_s, dtype=float)
    w = np.asarray(omega_b_rad_s, dtype=float)
    f = np.asarray(f_b_m_s2, dtype=float)
    if t.ndim != 1 or t.shape[0] < 2 or w.shape != (t.shape[0], 3) or f.shape != w.shape:
        raise ValueError("integrate_motion needs t_s (n,), omega_b_rad_s and f_b_m_s2 (n, 3), n >= 2")
    dt = np.diff(t)
    if not (np.all(dt > 0) and np.all(np.isfinite(w)) and np.all(np.isfinite(f))):
        raise ValueError("integrate_motion needs increasing times and finite samples")
    t_rel = t - t[0]
    duration = float(t_rel[-1])
    omega_ie = earth_rate_ned_rad_s(start.lat_rad)
    c0 = dcm_body_to_ned(start.roll_rad, start.pitch_rad, start.heading_rad)
    c = rodrigues(-t_rel[:, None] * omega_ie[None, :]) @ c0 @ body_rotations(t, w)  # (n, 3, 3)
    f_n = np.einsum("nij,nj->ni", c, f)
    g_n = np.array([0.0, 0.0, start.gravity_m_s2])
    v0 = _cumtrapz(f_n + g_n, dt)
    p0 = _cumtrapz(v0, dt)
    # Coriolis and the turn of gravity towards the Earth's centre as the vehicle moves off
    # (g^n(p) = g (-p_N / R, -p_E / R, 1): the Schuler feedback), both to first order in p0
    radius = math.sqrt(math.prod(radii_of_curvature_m(start.lat_rad)))
    schuler = np.array([start.gravity_m_s2 / radius] * 2 + [0.0])
    ip0 = _cumtrapz(p0, dt)
    v = v0 - 2.0 * np.cross(omega_ie, p0) - schuler * ip0
    p = p0 - 2.0 * np.cross(omega_ie, ip0) - schuler * _cumtrapz(ip0, dt)
    v_end, p_end = v[-1], p[-1]

    # heading change: yaw of the body x axis, second rest against the first, the second taken from
    # its own meridian, which has turned by the convergence dlon sin(lat) = d_E tan(lat) / N
    yaw = math.atan2(c[-1, 1, 0], c[-1, 0, 0])
    n_m = radii_of_curvature_m(start.lat_rad)[1]
    convergence = float(p[-1, 1]) * math.tan(start.lat_rad) / n_m
    turn = math.remainder(yaw - start.heading_rad + convergence, 2.0 * math.pi)
    # the angle turned on the way (for the scale factor), from the yaw rate about the vertical
    yaw_path = np.unwrap(np.arctan2(c[:, 1, 0], c[:, 0, 0]))
    turned = float(np.sum(np.abs(np.diff(yaw_path))))

    # Jacobians of the acceleration error at each sample w.r.t. s = (b_a (3), psi_D0, b_g (3))
    g = start.gravity_m_s2
    lev = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 0.0]]) @ c0 / g  # psi0(b_a)
    fx = _skew(f_n)
    big_g = -_cumtrapz(c, dt)  # psi(t) from the gyro bias: -int C dt
    ja = np.empty((t.shape[0], 3, 7))
    ja[:, :, 0:3] = fx @ lev + c
    ja[:, :, 3] = fx[:, :, 2]  # [f]x e_D
    ja[:, :, 4:7] = fx @ big_g
    jv = _cumtrapz(ja, dt)[-1]
    jp = _cumtrapz(_cumtrapz(ja, dt), dt)[-1]
    sig_h = start.sigma_heading_rad
    heading_known = math.isfinite(sig_h) and sig_h < 1.0
    s_var = np.array([errors.accel_bias_m_s2**2] * 3 + [sig_h**2 if heading_known else 0.0]
                     + [errors.gyro_bias_rad_s**2] * 3)
    j = np.vstack([jp, jv])  # (6, 7)
    cov = (j * s_var) @ j.T
    qa, qg = errors.accel_psd_m2_s3, errors.gyro_psd_rad2_s
    tt = duration
    noise = np.array([[qa * tt**3 / 3 + g**2 * qg * tt**5 / 20, qa * tt**2 / 2 + g**2 * qg * tt**4 / 8],
                      [qa * tt**2 / 2 + g**2 * qg * tt**4 / 8, qa * tt + g**2 * qg * tt**3 / 3]])
    cov += np.kron(noise, np.eye(3))
    path_m = float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)))
    cov[:3, :3] += ((errors.accel_scale * float(np.linalg.norm(p_end))) ** 2
                    + (NUMERIC_ERROR_PER_M * path_m) ** 2) * np.eye(3)
    if not heading_known:  # the direction of the displacement is unknown: all of it, any way
        cov[:2, :2] += float(p_end[:2] @ p_end[:2]) * np.eye(2)
    p_pv, p_vv = cov[:3, 3:], cov[3:, 3:]
    gain = np.linalg.solve(p_vv, p_pv.T).T  # P_pv P_vv^-1
    p_cond = p_end - gain @ v_end
    cov_p = cov[:3, :3] - gain @ p_pv.T
    chi2 = float(v_end @ np.linalg.solve(p_vv, v_end))

    # the heading's error accrued on the way: (G(T) b_g)_D, angle random walk, scale factor
    # and what the gyro's fills missed (fill_variance). Only here: the velocity at the second
    # rest is tested against the sensors' own errors, so a motion whose fills moved it off (1.5 m/s
    # after a 51 s drive at 13 % loss) stays "not followed" rather than followed more loosely.
    var_turn = (float(np.sum(big_g[-1, 2] ** 2)) * errors.gyro_bias_rad_s**2
                + qg * tt + fill_variance(t, w, real) + (errors.gyro_scale * turned) ** 2)
    cov_ne = 0.5 * (cov_p[:2, :2] + cov_p[:2, :2].T)
    return Motion(duration, p_cond[:2].copy(), cov_ne, turn, math.sqrt(var_turn), v_end.copy(), chi2)
