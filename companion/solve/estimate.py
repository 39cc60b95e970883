"""One stationary segment -> one Fix: measurement covariance, solve, and the verdict on validity.

The covariance adds what the data cannot show (residual bias, int16 truncation) to what they show
(batch-means scatter); ``valid`` is true only when every check a user would care about passes.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from companion.autopilot import removed_cure
from companion.nav.constants import (
    DEG_PER_H_TO_RAD_S,
    EARTH_RATE_RAD_S,
    STANDARD_GRAVITY_M_S2,
    WGS84_A_M,
)
from companion.nav.multiposition import MultiPosition
from companion.nav.solution import FixSolution, curvature_noise_m2, too_uncertain_towards, with_position_noise
from companion.settings import PipelineSettings
from companion.solve.carry import HeldSighting, carried_covariance, carried_notes
from companion.solve.fix import Fix
from companion.solve.segment import SegmentSummary

if TYPE_CHECKING:  # the fusion solver is imported by the first fix (start-up stays light)
    from companion.nav.fusion import FusedFix

# Fail safe when the datasheet values are not configured (README, Configuration): assume consumer MEMS.
UNKNOWN_GYRO_BIAS_DEG_H = 180.0  # 0.05 deg/s in-run after boot calibration: 12x the Earth rate
UNKNOWN_ACCEL_BIAS_MG = 50.0  # top of the consumer range (docs/physics.md grade table)
UNKNOWN_SCALE_PPM = 10000.0  # consumer MEMS scale-factor error (1 %), gyro and accelerometer
# Gyro error / Earth rate above which heading is worse than ~6 deg even at the equator.
NO_NORTH_RATIO = 0.1
# |mean gyro| must be within this many 1-sigma (plus 2 % of Omega for scale errors) of Omega.
EARTH_RATE_CONSISTENCY_SIGMA = 5.0
CALIBRATED_AWAY_RATIO = 0.5  # below this fraction of Omega: the boot calibration removed it
# A fix from two or more landmarks is first-order: not valid where its 1-sigma towards a landmark
# exceeds this share of the distance to it (at 0.25, 4 sigma reached the landmark itself, and two
# bearings 4 and 7 km away with 1 km of 1-sigma gave a valid fix 13 of its sigmas off).
NONLINEAR_FRACTION = 0.15
# First-order propagation through atan2 holds while the gyro's 1-sigma error is small against its
# reading; beyond 30 % (17 deg of direction) latitude and heading are reported as unknown (inf).
LINEAR_LIMIT = 0.3
# A rest "lasts min_rest_s" within one tick of the finest IMU clock (time_usec): the pipeline
# fires the first fix at the first sample with t >= t_first + min_rest_s, and t - t_first can
# then round to a hair below min_rest_s (10.0 s "shorter than 10 s" was the first fix's verdict).
DURATION_TOLERANCE_S = 1e-6


class StreamFacts(NamedTuple):
    """What is known about the IMU stream itself (from the ingestion and the sample clock)."""

    imu_message: str
    rate_hz: float
    gyro_lsb_rad_s: float = 0.0  # 0 for float fields; 1e-3 for SCALED_IMU*/RAW_IMU (truncated)
    accel_lsb_m_s2: float = 0.0  # 0 for float fields; 9.80665e-3 for SCALED_IMU*/RAW_IMU
    calibration_note: str = ""  # ingestion's reason to think the Earth rate was removed
    autopilot: str = ""  # companion.autopilot kind of the sender ("" unknown): which advice to give


def gyro_bias_rad_s(settings: PipelineSettings) -> float:
    """Configured 1-sigma residual gyro bias, rad/s (unknown -> consumer MEMS)."""
    b = settings.gyro_bias_deg_h
    return (UNKNOWN_GYRO_BIAS_DEG_H if b is None else b) * DEG_PER_H_TO_RAD_S


def accel_bias_m_s2(settings: PipelineSettings) -> float:
    """Configured 1-sigma residual accelerometer bias, m/s^2 (unknown -> consumer MEMS)."""
    b = settings.accel_bias_mg
    return (UNKNOWN_ACCEL_BIAS_MG if b is None else b) * 1e-3 * STANDARD_GRAVITY_M_S2


# A Gauss-Markov bias whose Allan deviation peaks at 0.664 B (IEEE Std 952, the flicker floor)
# has a stationary 1-sigma of 0.664 B / (0.4365 sqrt 2): El-Sheimy et al. (IEEE TIM 57(1), 2008)
# give the peak as 0.4365 q sqrt(T) for the driving noise q, whose stationary variance is
# sigma^2 = q^2 T / 2, so the peak is 0.6174 sigma (at tau = 1.89 T): sigma = 1.08 B.
GM_SIGMA_PER_BIAS_INSTABILITY = 0.664 / (0.4365 * math.sqrt(2.0))


def gyro_drift_rad_s(settings: PipelineSettings) -> float:
    """1-sigma of the gyro bias's wander between two rests, rad/s: from the datasheet's bias
    instability, else (unknown) as large as the whole configured residual bias."""
    b = settings.gyro_bias_instability_deg_h
    if b is None:
        return gyro_bias_rad_s(settings)
    return GM_SIGMA_PER_BIAS_INSTABILITY * b * DEG_PER_H_TO_RAD_S


def noise_density(summary: SegmentSummary) -> float:
    """The gyro's white-noise density q (rad^2/s, per axis, the mean of the three) that the rest
    measured: its mean's variance is q / T for a plain mean of T seconds, and sum(w^2) / sum(w)^2
    of the per-sample variance for the tapered one (``variance_factor``), so
    q = var(mean) / variance_factor * (T / samples). A rotation integrated over dt from that gyro
    carries q dt of variance per axis (IEEE Std 952: angle random walk)."""
    if summary.samples < 2 or not summary.variance_factor > 0:
        return 0.0
    per_sample = float(np.trace(summary.cov_omega_rad2_s2)) / 3.0 / summary.variance_factor
    return per_sample * summary.duration_s / summary.samples


def scale_error(ppm: float | None) -> float:
    """A configured 1-sigma scale-factor error as a fraction (unknown -> consumer MEMS)."""
    return (UNKNOWN_SCALE_PPM if ppm is None else ppm) * 1e-6


def measurement_covariances(summary: SegmentSummary, settings: PipelineSettings,
                            stream: StreamFacts) -> tuple[np.ndarray, np.ndarray]:
    """Covariance (3x3 each) of the mean gyro (rad^2/s^2) and mean specific force (m^2/s^4) errors.

    data covariance (batch means) + residual bias^2 I (a constant bias is unobservable at rest:
    no amount of data removes it) + truncation. ArduPilot truncates toward zero, so an int16 mean
    is off by up to 1 LSB per axis, depending on noise and signal: modelled as uniform on
    [-1, 1] LSB, variance LSB^2 / 3, never averaged down.
    """
    eye = np.eye(3)
    cov_w = summary.cov_omega_rad2_s2 + (gyro_bias_rad_s(settings) ** 2
                                         + stream.gyro_lsb_rad_s**2 / 3.0) * eye
    cov_f = summary.cov_f_m2_s4 + (accel_bias_m_s2(settings) ** 2
                                   + stream.accel_lsb_m_s2**2 / 3.0) * eye
    return 0.5 * (cov_w + cov_w.T), 0.5 * (cov_f + cov_f.T)


def sensor_verdict(settings: PipelineSettings, stream: StreamFacts) -> str:
    """What this IMU (as configured) and this stream can deliver, in a short phrase."""
    err = max(gyro_bias_rad_s(settings), stream.gyro_lsb_rad_s / math.sqrt(3.0))
    ratio = err / EARTH_RATE_RAD_S
    if ratio >= NO_NORTH_RATIO:
        return "cannot find north"
    # latitude error ~ b / Omega rad (docs/physics.md "Error models"), in metres on the Earth
    if WGS84_A_M * ratio <= settings.max_sigma_m:
        return "navigation grade: latitude and heading"
    return "tactical: heading only"


def _times(ratio: float) -> str:
    """12x, 0.53x: two significant figures, never an exponent."""
    return f"{ratio:.0f}x" if ratio >= 10 else f"{ratio:.2g}x"


def _metres(x: float) -> str:
    if not math.isfinite(x):
        return "unknown"
    return f"{x / 1000.0:.1f} km" if x >= 1000.0 else f"{x:.0f} m"


def _sensor_reasons(summary: SegmentSummary, settings: PipelineSettings, stream: StreamFacts,
                    cov_w: np.ndarray) -> tuple[list[str], bool]:
    """The sensor's reasons against a fix, and whether every one of them is cured by a longer rest
    (only the gyro noise is: a bias, a resolution or a removed Earth rate stays)."""
    reasons = []
    noise_only = 0  # how many of them a longer rest cures
    msg = stream.imu_message or "IMU"
    lsb = stream.gyro_lsb_rad_s
    resolves = True
    if lsb >= EARTH_RATE_RAD_S:
        resolves = False
        reasons.append(
            f"{msg} gyro resolution {lsb * 1e3:.3g} mrad/s ({lsb / DEG_PER_H_TO_RAD_S:.0f} deg/h) "
            f"is {lsb / EARTH_RATE_RAD_S:.0f}x the Earth rate: use HIGHRES_IMU"
        )
    bias = gyro_bias_rad_s(settings)
    if bias >= NO_NORTH_RATIO * EARTH_RATE_RAD_S:  # the same line as sensor_verdict draws
        resolves = resolves and bias < EARTH_RATE_RAD_S
        assumed = ("" if settings.gyro_bias_deg_h is not None
                   else " (gyro_bias_deg_h not set: assuming consumer MEMS)")
        reasons.append(
            f"gyro bias {bias / DEG_PER_H_TO_RAD_S:.3g} deg/h{assumed} is "
            f"{_times(bias / EARTH_RATE_RAD_S)} the Earth rate: this IMU cannot find north"
        )
    if not stream.rate_hz >= settings.estimate.min_rate_hz:
        reasons.append(f"IMU at {stream.rate_hz:.3g} Hz is too slow "
                       f"(min_rate_hz {settings.estimate.min_rate_hz:g})")
    if stream.calibration_note:
        reasons.append(stream.calibration_note)
    norm = float(np.linalg.norm(summary.omega_b_rad_s))
    sigma = _gyro_sigma(cov_w)
    if resolves and not sigma < LINEAR_LIMIT * min(norm, EARTH_RATE_RAD_S):
        ratio = sigma / max(min(norm, EARTH_RATE_RAD_S), 1e-300)
        noise_only += 1
        reasons.append(f"gyro 1-sigma {sigma / DEG_PER_H_TO_RAD_S:.3g} deg/h is {ratio:.2g}x the "
                       "Earth-rate signal: latitude and heading unknown")
    if resolves:
        tol = _earth_rate_tolerance(sigma)
        ratio = norm / EARTH_RATE_RAD_S
        b_deg_h = bias / DEG_PER_H_TO_RAD_S
        if norm < EARTH_RATE_RAD_S - tol and ratio < CALIBRATED_AWAY_RATIO:
            reasons.append(f"gyro reads {ratio:.2g}x the Earth rate at rest: "
                           f"{removed_cure(stream.autopilot)}")
        elif norm < EARTH_RATE_RAD_S - tol:
            reasons.append(f"gyro reads {ratio:.2g}x the Earth rate at rest: a bias or scale "
                           f"error beyond gyro_bias_deg_h {b_deg_h:.3g}")
        elif norm > EARTH_RATE_RAD_S + tol:
            reasons.append(f"gyro reads {ratio:.2g}x the Earth rate at rest: a bias beyond "
                           f"gyro_bias_deg_h {b_deg_h:.3g}, or the vehicle was turning")
    return reasons, noise_only == len(reasons)


def rest_long_enough(duration_s: float, min_rest_s: float) -> bool:
    return duration_s >= min_rest_s - DURATION_TOLERANCE_S


def _earth_rate_tolerance(sigma_rad_s: float) -> float:
    """How far |mean gyro| may stray from Omega before the error model is plainly violated."""
    return EARTH_RATE_CONSISTENCY_SIGMA * sigma_rad_s + 0.02 * EARTH_RATE_RAD_S


def _linear_ok(omega_b_rad_s: np.ndarray, cov_w: np.ndarray) -> bool:
    """First-order sigmas mean something only if the gyro error is small against the Earth rate
    it is supposed to measure and the reading is consistent with it. A reading of 70x Omega is
    bias, not Earth rate: propagating a small covariance around it would be over-confident."""
    norm = float(np.linalg.norm(omega_b_rad_s))
    sigma = _gyro_sigma(cov_w)
    consistent = abs(norm - EARTH_RATE_RAD_S) <= _earth_rate_tolerance(sigma)
    return consistent and sigma < LINEAR_LIMIT * min(norm, EARTH_RATE_RAD_S)


def _gyro_sigma(cov_w: np.ndarray) -> float:
    return math.sqrt(max(float(np.max(np.linalg.eigvalsh(cov_w))), 0.0))


def _opt(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def _bias_floor(cov: np.ndarray, data: np.ndarray) -> np.ndarray:
    """What a longer rest does not average down: the configured bias and the truncation."""
    return cov - data


def _sigma_floor_m(fused: FusedFix, summary: SegmentSummary, cov_w: np.ndarray, cov_f: np.ndarray) -> float:
    """Horizontal 1-sigma of this fix with the batch-means part gone: the T -> inf limit of
    _time_to_valid_s's model, what an endless rest at this pose reaches."""
    return fused.linearization.horizontal_sigma_m(
        _bias_floor(cov_w, summary.cov_omega_rad2_s2), _bias_floor(cov_f, summary.cov_f_m2_s4))


def _time_to_valid_s(fused: FusedFix, summary: SegmentSummary, cov_w: np.ndarray, cov_f: np.ndarray,
                     settings: PipelineSettings, carried_var_m2: float = 0.0) -> float | None:
    """IMU seconds still needed at rest for the horizontal 1-sigma to meet max_sigma_m (the batch-
    means part of the covariance falls as 1/T, the bias floor stays) and for the rest to last
    min_rest_s; None when the floor alone never gets there. ``carried_var_m2``: the largest
    variance of a carried sighting's displacement, which no rest shrinks (added in quadrature)."""
    if not carried_var_m2 < settings.max_sigma_m**2:
        return None
    target_m = math.sqrt(settings.max_sigma_m**2 - carried_var_m2)
    norm = float(np.linalg.norm(summary.omega_b_rad_s))
    from companion.nav.fusion import rest_time_to_sigma_s

    t_sigma = rest_time_to_sigma_s(
        fused.linearization, summary.cov_omega_rad2_s2, summary.cov_f_m2_s4,
        _bias_floor(cov_w, summary.cov_omega_rad2_s2), _bias_floor(cov_f, summary.cov_f_m2_s4),
        summary.duration_s, target_m,
        max_gyro_sigma_rad_s=LINEAR_LIMIT * min(norm, EARTH_RATE_RAD_S))
    if t_sigma is None:
        return None
    return max(t_sigma, settings.estimate.min_rest_s - summary.duration_s, 0.0)


def _notes(sol: FixSolution | None, fused: FusedFix | None, carried: Mapping[str, HeldSighting] | None,
           not_used: Sequence[str]) -> list[str]:
    """The fix's notes: the solver's remarks, how the carried sightings came here, what was left."""
    out = list(sol.problems) if sol is not None and sol.landmark is not None else []
    if carried and fused is not None:
        out.extend(carried_notes(carried, fused.landmarks_used))
    return out + list(not_used)


def _aligned(alignment: MultiPosition | None) -> tuple[float, float, np.ndarray] | None:
    if alignment is None:
        return None
    return alignment.lat_rad, alignment.heading_rad, alignment.cov_lat_heading


def estimate_fix(summary: SegmentSummary, settings: PipelineSettings, stream: StreamFacts, *,
                 alignment: MultiPosition | None = None,
                 carried: Mapping[str, HeldSighting] | None = None, not_used: Sequence[str] = ()) -> Fix:
    """The Fix of one segment with its uncertainty, ``valid`` and ``reason`` (all reasons, '; ').

    The position is one least-squares fix from the gyrocompass and every configured landmark's
    bearing and range (companion.nav.fusion); ``time_to_valid_s`` says how much longer to wait.
    ``alignment``: this rest joined to earlier ones at other headings (companion.nav.multiposition):
    its latitude and heading replace this rest's gyrocompass; the fix says "two-position".
    ``carried``: how each landmark of ``settings.landmarks`` came here (companion.solve.carry): the
    displacement's covariance of those carried from earlier rests enters the position's;
    ``not_used``: the notes of sightings that could not be carried, in words."""
    cov_w, cov_f = measurement_covariances(summary, settings, stream)
    reasons, waiting_helps = _sensor_reasons(summary, settings, stream, cov_w)
    if not rest_long_enough(summary.duration_s, settings.estimate.min_rest_s):
        reasons.append(f"rest of {summary.duration_s:.1f} s is shorter than min_rest_s "
                       f"{settings.estimate.min_rest_s:g} s")
    from companion.nav.fusion import solve_fused

    heading_reasons = len(reasons)  # the sensor's and the rest's: they concern the heading too
    fused: FusedFix | None = None
    try:
        fused = solve_fused(summary.omega_b_rad_s, summary.f_b_m_s2, cov_w, cov_f, settings.landmarks,
                            lat_method=settings.estimate.lat_method, lon_method=settings.estimate.lon_method,
                            vehicle_alt_m=settings.alt_m, aligned=_aligned(alignment))
    except ValueError as exc:
        reasons.append(f"no fix: {exc}")
        waiting_helps = False
    carried_var = 0.0
    if fused is not None and carried and fused.solution.ellipse is not None:
        cov_d = carried_covariance(carried, fused.landmarks_used)
        if cov_d is not None:
            fused = fused._replace(solution=with_position_noise(fused.solution, cov_d))
            carried_var = float(np.max(np.linalg.eigvalsh(cov_d)))
    used = [lm for lm in settings.landmarks if fused is not None and lm.name in fused.landmarks_used]
    if used and fused.solution.ellipse is not None:
        fused = fused._replace(solution=with_position_noise(
            fused.solution, curvature_noise_m2(fused.solution, used)))
    sol = fused.solution if fused is not None else None
    # beyond LINEAR_LIMIT the gyro direction is unknown: a first-order sigma would be far too small
    unknown = not _linear_ok(summary.omega_b_rad_s, cov_w)
    time_to_valid: float | None = None
    floor = math.inf
    if fused is not None and sol is not None:
        # what an endless rest reaches; a carried sighting's displacement never shrinks
        floor = math.hypot(_sigma_floor_m(fused, summary, cov_w, cov_f), math.sqrt(carried_var))
        if not settings.landmarks:
            reasons.append("; ".join(not_used) if not_used else "no landmark configured: longitude unknown")
            waiting_helps = False
        elif sol.landmark is None:
            reasons.extend(sol.problems or ("no landmark gave a longitude",))
            waiting_helps = False
        if fused.conflicts:
            reasons.extend(fused.conflicts)
            waiting_helps = False
        if len(fused.landmarks_used) >= 2 and sol.ellipse is not None:
            far = too_uncertain_towards(sol, used, NONLINEAR_FRACTION)
            if far is not None:
                reasons.append(far)
        limit = f"max_sigma_m {settings.max_sigma_m:g} m"
        lower_bound = sol.ellipse is None  # no longitude: latitude alone bounds it from below
        horizontal = sol.sigma_north_m if lower_bound else sol.ellipse.major_m
        horizontal = math.inf if unknown else horizontal
        if not math.isfinite(horizontal):
            reasons.append(f"horizontal 1-sigma unknown: not within {limit}")
        elif not horizontal <= settings.max_sigma_m:
            what = (f"at least {_metres(horizontal)} (latitude alone)" if lower_bound
                    else _metres(horizontal))
            reasons.append(f"horizontal 1-sigma {what} exceeds {limit}")
        if waiting_helps:
            time_to_valid = _time_to_valid_s(fused, summary, cov_w, cov_f, settings, carried_var)
            if time_to_valid is None:
                b_g = gyro_bias_rad_s(settings) / DEG_PER_H_TO_RAD_S
                b_a = accel_bias_m_s2(settings) / STANDARD_GRAVITY_M_S2 * 1e3
                reasons.append(f"a longer rest cannot make it valid: the residual bias alone (gyro "
                               f"{b_g:.3g} deg/h, accelerometer {b_a:.3g} mg) keeps the horizontal "
                               f"1-sigma at {_metres(floor)}")
    used_lon = fused.method if fused is not None and fused.landmarks_used else settings.estimate.lon_method
    deg = math.degrees
    common = dict(
        alt_m=settings.alt_m,
        t_start_s=summary.t_start_s,
        t_end_s=summary.t_end_s,
        samples=summary.samples,
        imu_message=stream.imu_message,
        method=f"{settings.estimate.lat_method}+{used_lon}",
        valid=not reasons,
        reason="; ".join(reasons),
        sensor_verdict=sensor_verdict(settings, stream),
        landmarks_used=list(fused.landmarks_used) if fused is not None else [],
        alignment="one-position" if alignment is None else "two-position",
        time_to_valid_s=time_to_valid,
        # cov_w >= its floor: where the fix's own gyro direction is known, the floor's is too
        sigma_floor_m=None if unknown else _opt(floor),
        notes="; ".join(_notes(sol, fused, carried, not_used) if settings.landmarks else ()),
        # The position's own reasons (no longitude, its 1-sigma) leave the heading as good as its
        # sigma; the sensor's, the rest's, a failed or non-linear solve, or a landmark conflict do not.
        heading_valid=(heading_reasons == 0 and fused is not None and not unknown and not fused.conflicts),
    )
    if sol is None:
        nan = math.nan
        return Fix(lat_deg=nan, lon_deg=None, heading_deg=nan, roll_deg=nan, pitch_deg=nan,
                   sigma_lat_deg=nan, sigma_lon_deg=None, sigma_heading_deg=nan,
                   sigma_north_m=nan, sigma_east_m=None, **common)
    ell = sol.ellipse
    inf = math.inf

    def sigma_deg(name: str) -> float:
        return inf if unknown and name in ("lat", "lon", "heading") else deg(sol.sigma(name))

    has_lon = math.isfinite(sol.lon_rad)
    return Fix(
        lat_deg=deg(sol.lat_rad),
        lon_deg=_opt(deg(sol.lon_rad)),
        heading_deg=deg(sol.heading_rad) % 360.0,
        roll_deg=deg(sol.roll_rad),
        pitch_deg=deg(sol.pitch_rad),
        sigma_lat_deg=sigma_deg("lat"),
        sigma_lon_deg=sigma_deg("lon") if has_lon else None,
        sigma_heading_deg=sigma_deg("heading"),
        sigma_north_m=inf if unknown else sol.sigma_north_m,
        sigma_east_m=(inf if unknown else sol.sigma_east_m) if has_lon else None,
        sigma_roll_deg=deg(sol.sigma("roll")),
        sigma_pitch_deg=deg(sol.sigma("pitch")),
        corr_north_east=None if unknown else _opt(sol.corr_north_east),
        ellipse_major_m=None if ell is None else (inf if unknown else ell.major_m),
        ellipse_minor_m=None if ell is None else (inf if unknown else ell.minor_m),
        ellipse_azimuth_deg=None if ell is None or unknown else deg(ell.azimuth_rad),
        landmark=sol.landmark,
        **common,
    )
