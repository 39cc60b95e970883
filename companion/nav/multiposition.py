"""Multi-position alignment: two or more rests at different headings (a turn of about 180 deg about
the vertical between them, as PADS-class survey systems and PSINS' two-position alignment do) give
the horizontal gyro bias, which one rest cannot tell from the Earth rate.

Model (Titterton & Weston, Strapdown Inertial Navigation Technology, 2nd ed., sec. 10.2.2, the
multi-position gyrocompass): at rest i, with roll r_i and pitch p_i levelled by its own mean specific
force and heading psi_i,

    omega_i = (1 + k) C_n^b(r_i, p_i, psi_i) Omega_n(lat) + b,   Omega_n = Omega (cos lat, 0, -sin lat),

one gyro bias b for every rest (the same power cycle) and one scale k of the Earth rate as the gyro
reads it. The bias also wanders in-run (a Gauss-Markov drift, the datasheet's bias instability):
each rest's part of it is taken as independent noise of 1-sigma ``drift_sigma_rad_s`` added to that
rest's gyro covariance (an upper bound: the drifts of nearby rests are correlated, which would let
more of them cancel). Without it a tactical gyro's drift between two rests a minute apart (0.1 deg/h
of instability) put the two-position heading 5 of its sigmas off.
Unknowns: lat, psi_1..psi_n, k, b (3). The observations are the mean gyro vectors with their noise
covariance (the batch-means one: no bias floor), b's prior N(0, sigma_b^2 I) (the
configured residual bias) and k's, loose (SCALE_PRIOR): as in the one-position atan2 latitude, the
Earth rate's magnitude (a gyro scale error) carries no latitude, only the ratio of the vertical to
the horizontal rate does. Gauss-Newton on the whitened residuals, numerical Jacobian; the
posterior covariance is (A^T A)^-1.

The headings of the rests are not independent: the gyro measured the turn between them. Alone, the
mean vectors leave one direction of the horizontal bias unknown (any bias on the perpendicular
bisector of the two horizontal readings fits them, with the turn angle free); the turn measured by
integrating the gyro from one rest to the next (companion.stream.turn) pins it. The gyro integrates the
body's rotation in inertial space: over the dt between the two reference samples the navigation
frame turned by Omega_n dt, and the bias added b dt, so the rotation it measures (body_i ->
body_(i-1)) is predicted as

    C = C_n^b(i-1) Exp(Omega_n(lat) dt) C_b^n(i) Exp(b dt)

(Titterton & Weston sec. 3.6: C_b^i = C_n^i C_b^n; the vehicle's own displacement, the transport
rate, is left out). The residual is the rotation vector between the measured and the predicted
rotation, in the level frame of the later rest, each axis whitened by the sum of the variances of
what the measured and the predicted rotation get wrong, independent of one another:

- the gyro's scale factor (and, taken as no larger, its axis misalignment): TURN_SCALE_ERROR of the
  angle turned, on every axis, at least TURN_SIGMA_FLOOR_RAD;
- the gyro's white noise integrated over dt: a random walk of variance q dt per axis, q the noise
  density the rest measured (``Position.rotation_var_rad2``, IEEE Std 952's angle random walk);
- the bias's in-run drift, which the common b leaves out: at most drift_sigma dt per axis;
- the tilt of both rests, taken from their accelerometers: an accelerometer bias tilts the level
  frame by e (body-fixed, 1-sigma ``level_sigma_rad`` = bias / g per horizontal axis), and the
  predicted rotation errs by e - R^T e for a turn R about the vertical by theta: horizontally,
  of variance 2 (1 - cos theta) level_sigma^2 per axis (nothing on the vertical, to first order).
  For a tactical accelerometer (0.5 mg) after a 90 deg turn that is 0.7 mrad, more than the scale
  factor's 0.5; left out, the turn's horizontal residual, which only the bias (b dt) can absorb,
  pulled the bias and with it the fix: with a 1 mg bias the latitude 7 and the heading 1.6 times
  their sigmas rms (a Monte Carlo in tests/test_nav_multiposition.py), and in a tactical
  operation of the scenario bench the heading 1.18 times (0.84 with the term).

What the turn removes: b's component along the horizontal, which flips sign in the navigation frame
while b does not; the vertical component keeps the same sign in every rest, so it stays where its
prior puts it, and with it the latitude error b_z cos(lat) / Omega that it causes: two positions
sharpen the heading, not the latitude's vertical-bias floor. The tilt of each rest is taken from its
accelerometers as exact (its error, accel bias / g, enters the heading as tan(lat) times it: below
0.002 deg for a navigation-grade accelerometer); the accelerometer biases are not estimated.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from companion.nav._check import covariance, vector3
from companion.nav.alignment import gyrocompass, latitude, level_attitude
from companion.nav.constants import earth_rate_ned_rad_s
from companion.nav.rotation import dcm_body_to_ned, rodrigues

MAX_ITERATIONS = 20
STEP_TOLERANCE_RAD = 1e-12
MIN_TURN_RAD = math.radians(60.0)  # rests closer in heading than this add too little
SCALE_PRIOR = 1e3  # 1-sigma of k: free, the magnitude of the Earth rate read is not used for latitude


TURN_SCALE_ERROR = 1e-4  # 1-sigma of a turn integrated by the gyro, per radian turned (100 ppm)
TURN_SIGMA_FLOOR_RAD = 1e-4


class Position(NamedTuple):
    """One rest: its mean gyro and specific force (body frame) and the gyro mean's noise covariance
    (the data alone: no bias floor); for every rest but the first, the rotation the gyro measured
    from the previous rest's reference sample to this one's (body_now -> body_prev, raw: Earth
    rate and bias included), the seconds between them and the variance per axis its white noise
    adds to that rotation (module docstring)."""

    omega_b_rad_s: np.ndarray
    f_b_m_s2: np.ndarray
    cov_omega_rad2_s2: np.ndarray
    rotation_from_previous: np.ndarray | None = None
    dt_from_previous_s: float = 0.0
    rotation_var_rad2: float = 0.0  # per axis: the gyro's white noise integrated over dt (q dt)


class MultiPosition(NamedTuple):
    lat_rad: float
    heading_rad: float  # of the last position, [0, 2 pi)
    cov_lat_heading: np.ndarray  # 2x2 posterior over (lat, heading of the last position)
    bias_rad_s: np.ndarray  # estimated gyro bias (body frame)
    cov_bias: np.ndarray  # 3x3
    headings_rad: tuple[float, ...]  # of every position, in order
    turn_rad: float  # the largest heading difference between the last position and another
    iterations: int


def heading_difference(a_rad: float, b_rad: float) -> float:
    """|a - b| wrapped to [0, pi]."""
    return abs((a_rad - b_rad + math.pi) % (2.0 * math.pi) - math.pi)


def _predicted(x: np.ndarray, levels: Sequence[tuple[float, float]]) -> np.ndarray:
    lat, k, b = x[0], x[-4], x[-3:]
    omega_n = (1.0 + k) * earth_rate_ned_rad_s(float(lat))
    return np.concatenate([dcm_body_to_ned(r, p, float(psi)).T @ omega_n + b
                           for (r, p), psi in zip(levels, x[1:-4], strict=True)])


def solve_positions(positions: Sequence[Position], bias_sigma_rad_s: float, *,
                    lat_method: str = "atan2", drift_sigma_rad_s: float = 0.0,
                    turn_scale_error: float = TURN_SCALE_ERROR,
                    level_sigma_rad: float = 0.0) -> MultiPosition:
    """The joint solution of every position (the last one is where the vehicle stands now).
    ``drift_sigma_rad_s``: 1-sigma of the bias each rest has apart from the common one (module
    docstring); ``turn_scale_error``: the measured turns' 1-sigma per radian turned;
    ``level_sigma_rad``: 1-sigma per horizontal axis of each rest's tilt as its accelerometers
    give it (accelerometer bias / g)."""
    if len(positions) < 2:
        raise ValueError("a multi-position alignment needs at least two rests")
    if not (bias_sigma_rad_s > 0 and math.isfinite(bias_sigma_rad_s)):
        raise ValueError(f"bias_sigma_rad_s must be finite and > 0, got {bias_sigma_rad_s}")
    ws = [vector3("omega_b_rad_s", p.omega_b_rad_s) for p in positions]
    fs = [vector3("f_b_m_s2", p.f_b_m_s2) for p in positions]
    covs = [covariance("cov_omega_rad2_s2", p.cov_omega_rad2_s2, 3) + drift_sigma_rad_s**2 * np.eye(3)
            for p in positions]
    levels = [level_attitude(f) for f in fs]
    n = len(positions)
    turns = []  # (i, measured rotation, its yaw seen from the previous level frame, whitening, dt)
    for i in range(1, n):
        rot = positions[i].rotation_from_previous
        if rot is None:
            raise ValueError("every rest after the first needs the rotation measured since the previous one")
        rot = np.asarray(rot, dtype=float)
        composed = dcm_body_to_ned(*levels[i - 1], 0.0) @ rot
        dpsi = math.atan2(composed[1, 0], composed[0, 0])
        dt = float(positions[i].dt_from_previous_s)
        var = (max(TURN_SIGMA_FLOOR_RAD, turn_scale_error * abs(dpsi)) ** 2
               + max(0.0, float(positions[i].rotation_var_rad2)) + (drift_sigma_rad_s * dt) ** 2)
        tilt = 2.0 * (1.0 - math.cos(dpsi)) * level_sigma_rad**2  # e - R^T e, horizontal only
        sigma = np.sqrt(np.array([var + tilt, var + tilt, var]))
        # the residual is in the later rest's body frame: into its level frame, then per axis
        turns.append((i, rot, dpsi, dcm_body_to_ned(*levels[i], 0.0) / sigma[:, None], dt))
    # whitening of the gyro observations: L_i with L_i^T L_i = C_i^-1 (Cholesky of the inverse)
    try:
        white = [np.linalg.cholesky(np.linalg.inv(c)).T for c in covs]
    except np.linalg.LinAlgError:
        raise ValueError("cov_omega_rad2_s2 must be positive definite (the noise of each rest)") from None
    # start: each rest's own gyrocompass, the mean latitude, no bias
    x = np.zeros(n + 5)  # lat, psi_1..psi_n, k, b
    x[0] = float(np.mean([latitude(w, f, lat_method) for w, f in zip(ws, fs, strict=True)]))
    x[1] = gyrocompass(ws[0], fs[0]).heading_rad
    for i, _, dpsi, *_ in turns:  # the turns measured, not each rest's own (biased) gyrocompass
        x[i + 1] = x[i] + dpsi
    obs = np.concatenate(ws)

    def residual(xv: np.ndarray) -> np.ndarray:
        d = obs - _predicted(xv, levels)
        r = [white[i] @ d[3 * i:3 * i + 3] for i in range(n)]
        # the turns: nominal Earth rate (a scale error of the gyro is in the turn's own sigma)
        omega_n = earth_rate_ned_rad_s(float(xv[0]))
        t = []
        for i, rot, _, whiten, dt in turns:
            predicted = (dcm_body_to_ned(*levels[i - 1], float(xv[i])).T @ rodrigues((omega_n * dt)[None])[0]
                         @ dcm_body_to_ned(*levels[i], float(xv[i + 1])) @ rodrigues((xv[-3:] * dt)[None])[0])
            m = predicted.T @ rot  # identity when they agree: its small-angle rotation vector
            t.append(whiten @ np.array([m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]]) / 2.0)
        return np.concatenate([*r, *t, [xv[-4] / SCALE_PRIOR], xv[-3:] / bias_sigma_rad_s])

    iterations = 0
    for iterations in range(1, MAX_ITERATIONS + 1):  # noqa: B007 (the count is reported)
        r0 = residual(x)
        jac = np.empty((r0.size, x.size))
        for j in range(x.size):  # angles and k: 1e-7; the model is linear in b: any step is exact
            h = 1e-7 if j < n + 2 else bias_sigma_rad_s
            dx = np.zeros(x.size)
            dx[j] = h
            jac[:, j] = (residual(x + dx) - residual(x - dx)) / (2.0 * h)
        step, *_ = np.linalg.lstsq(jac, -r0, rcond=None)
        x = x + step
        if np.max(np.abs(step[:n + 1])) < STEP_TOLERANCE_RAD:
            break
    if not (np.isfinite(x).all() and np.isfinite(jac).all() and abs(x[0]) <= math.pi / 2):
        raise ValueError("the multi-position alignment did not converge to a latitude")
    _, sv, vt = np.linalg.svd(jac, full_matrices=False)  # (A^T A)^-1 without forming A^T A
    cov = (vt.T / sv**2) @ vt
    headings = tuple(float(h % (2.0 * math.pi)) for h in x[1:n + 1])
    last = n  # index of the last heading in x
    idx = [0, last]
    turn = max(heading_difference(headings[-1], h) for h in headings[:-1])
    return MultiPosition(float(x[0]), headings[-1], cov[np.ix_(idx, idx)], x[-3:].copy(),
                         cov[-3:, -3:], headings, turn, iterations)
