"""Whole simulated operations for the honesty test: taxi, rests, turns in place, short drives, rests
again; engine vibration, lossy links and landmark sightings, each drawn from one seed; then the
live pipeline run on them and every fix it would publish measured against the simulated truth.

The truth is what was simulated, never the service's own math:
- kinematics: the local-geographic (NED) mechanisation run backwards, as sitl_replay.scenario does
  (Titterton & Weston, Strapdown Inertial Navigation Technology, 2nd ed., sec. 3.5.3):
      omega_ib^b = C_n^b (omega_ie^n + omega_en^n + omega_nb^n),   omega_nb^n = (0, 0, dpsi/dt)
      f^n = dv^n/dt + (2 omega_ie^n + omega_en^n) x v^n - g^n       (WGS84 normal gravity)
  with raised-cosine profiles (heading S(u) = u - sin(2 pi u) / (2 pi); speed up, cruise, brake)
  so the vehicle starts and stops with zero rate and acceleration; drives weave (steering);
  constant roll and pitch; positions by
  the trapezoidal rule, pinned at the first rest to the operation's site.
- the sensor: sitl_replay.imu.simulate's error model of the grade (turn-on bias, angle and velocity
  random walk, Gauss-Markov drift, scale factor, misalignment). Its sensor equation is linear,
      omega = M_g (omega_true + vib) + b_g + gm_g + n_g,
  so simulating the same seed standing still for the same number of samples and taking away
  M_g omega_true leaves exactly this seed's b + gm + n, which go on top of M (our omega_true + vib).
- vibration (zero-mean, all the time, engine on): "tones": one or two sinusoids at 37-43 Hz whose
  amplitude wanders (slow random modulation, 15 % rms over tens of seconds) and whose frequency
  drifts by a few hundredths of a Hz; "broadband": Gaussian noise flat from f_lo (10-25 Hz) to the
  Nyquist frequency, nothing below (the detector's default low-pass is made for vibration above
  ~10 Hz; below, the README says to lengthen [detector] window_s). And while the vehicle moves,
  whatever the engine does, the ride shakes it: broadband noise above 10 Hz scaled by the speed and
  the turn rate, whose integral over each motion phase is zero (the attitude and velocity at the
  next rest are the kinematics'): without it a drive at steady speed is, to an IMU, a rest.
- loss (one HIGHRES_IMU sample per frame, so a lost frame is a lost sample; the kept samples keep
  their time stamps): "random" (independent, up to 20 %), "bursty" (Gilbert-Elliott, mean burst
  2-40 frames, sitl_replay.degrade.GilbertElliott), "outage" (one to three stops of 2-60 s, each
  inside a rest or inside a motion phase, never across a start or stop of motion).
- landmarks: one to three, 2-8 km from the rest they were sighted at, bearing = geographiclib
  azimuth from that rest's true position minus the true heading + N(0, sigma), and for some a laser
  (slant) range = the ECEF distance + N(0, sigma). "configured": every landmark in
  PipelineSettings.landmarks, sighted at the FIRST rest; "live": Pipeline.add_sighting at a random
  time inside a random rest, seen from that rest.

The pipeline's API and semantics assumed (companion.pipeline, companion.settings):
    Pipeline(PipelineSettings(gyro_bias_deg_h, accel_bias_mg, landmarks, alt_m, estimate)),
    .feed(ImuBatch(t_s, omega_b_rad_s, f_b_m_s2)) -> events, .finish() -> events, .state,
    .add_sighting(Landmark) -> (events, why not | None), taken only in state "collecting"/"fixed";
    events FixUpdate(fix, final) and SegmentEnded(rest_start_t_s, rest_end_t_s, ..., cause).
    A configured landmark is a sighting taken at the pipeline's FIRST rest, a live one belongs to
    the rest it arrives in; a later rest may carry either (turn and displacement integrated, with
    their uncertainty) or drop it. Nothing here depends on which: the property is on every fix.
    The grades are configured as a user with the datasheet would: turn-on bias and in-run drift
    (bias instability as a Gauss-Markov sigma) root-sum-squared (configured_bias).

API:
    draw_operation(seed, *, grade=None, vibration=None, loss=None, sighting=None, rate_hz=100)
        -> Operation (what will happen; kinds may be forced, the rest is drawn from the seed)
    simulate_operation(op) -> OperationSim (samples kept, truth rests, landmarks, settings)
    run_operation(sim) -> OperationRun (every published fix measured, segments matched)
    check_operation(run) -> list[str] (one line per violated property, naming scenario and fix)
    evaluate(case) -> Outcome   all of the above for one case (seed, kinds...), picklable (workers)
    evaluate_all(cases, processes=2) -> list[Outcome]
    split_without_loss(outcome) -> bool | None   does the lossless twin split its rests too?
    coverage(records) -> dict  (per-axis and chi-square(2) coverage of a list of FixRecords)
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np
from geographiclib.geodesic import Geodesic

from companion.nav import Landmark
from companion.nav.constants import EARTH_RATE_RAD_S, WGS84_A_M, WGS84_E2, normal_gravity_m_s2
from companion.pipeline import FixUpdate, ImuBatch, Pipeline, SegmentEnded
from companion.settings import EstimateSettings, PipelineSettings
from sitl_replay.degrade import GilbertElliott
from sitl_replay.grades import gm_sigma_from_bias_instability
from sitl_replay.grades import grade as imu_grade
from sitl_replay.imu import simulate
from sitl_replay.scenario import Scenario, radii_m

DEG = math.pi / 180.0
GEOD = Geodesic.WGS84
GRADES = ("navigation", "tactical")
VIBRATIONS = ("off", "tones", "broadband")
LOSSES = ("none", "random", "bursty", "outage")
SIGHTINGS = ("configured", "live")
BOOT_S = 10.0  # the autopilot's boot rest before the log starts (not logged)
SIGMA_BOUND = 4.0  # a valid fix lies within this many of its own sigmas of the truth
SPAN_TOLERANCE_S = 3.0  # a detected rest's start and end against the truth's
SHORT_REST_S = 10.0
# Drives weave (steering: +-4 deg of heading every ~6 s, a few deg/s of yaw rate): a drive at
# steady speed in a straight line is, to an IMU, a rest (constant velocity cannot be sensed), and
# one under vibration a detector cannot tell from rest is no test of the fixes.
WEAVE_RAD = 4.0 * DEG
WEAVE_PERIOD_S = 6.0  # detected "rests" shorter than this (a pause in a taxi) are not rests


# ----------------------------------------------------------------------------- the plan


@dataclass(frozen=True)
class Phase:
    """One phase of the operation: "rest", "turn" (in place), "drive", "taxi", "drive_off"."""

    kind: str
    duration_s: float
    turn_deg: float = 0.0  # heading change over the phase (drives may turn too)
    distance_m: float = 0.0  # along-track distance (taxi, drive_off: cruising speed x duration)


@dataclass(frozen=True)
class LandmarkPlan:
    name: str
    distance_m: float  # from the rest it is sighted at
    azimuth_deg: float  # true azimuth from that rest
    height_m: float  # above the site
    sigma_bearing_deg: float
    sigma_range_m: float | None  # None: no laser range
    rest: int  # index of the rest it is sighted at
    at_fraction: float  # live: when in that rest (0..1 of the time after acquisition)


@dataclass(frozen=True)
class Operation:
    seed: int
    grade: str
    vibration: str
    loss: str
    sighting: str
    rate_hz: float
    lat_deg: float
    lon_deg: float
    alt_m: float
    heading_deg: float  # at the first rest
    roll_deg: float
    pitch_deg: float
    phases: tuple[Phase, ...]
    landmarks: tuple[LandmarkPlan, ...]
    loss_fraction: float = 0.0  # random / bursty: long-run share of lost frames
    mean_burst: float = 1.0  # bursty: mean run of lost frames
    outages: tuple[tuple[int, float, float], ...] = ()  # (phase index, start fraction, duration s)

    @property
    def n_rests(self) -> int:
        return sum(p.kind == "rest" for p in self.phases)

    def label(self) -> str:
        """Which scenario, in one line (what a failure message names)."""
        lms = ", ".join(f"{lm.name} {lm.distance_m / 1e3:.1f} km{' +range' if lm.sigma_range_m else ''}"
                        f" @rest {lm.rest}" for lm in self.landmarks)
        loss = {"none": "no loss", "random": f"random {self.loss_fraction:.0%}",
                "bursty": f"bursty {self.loss_fraction:.0%} (bursts {self.mean_burst:.0f})",
                "outage": f"{len(self.outages)} outage(s) " + "+".join(f"{d:.0f}s@{self.phases[i].kind}{i}"
                                                                   for i, _, d in self.outages)}[self.loss]
        moves = " ".join(f"{p.kind}({p.duration_s:.0f}s{f' {p.turn_deg:+.0f}deg' if p.turn_deg else ''}"
                         f"{f' {p.distance_m:.0f}m' if p.distance_m and p.kind == 'drive' else ''})"
                         for p in self.phases)
        return (f"seed {self.seed}: {self.grade}, {loss}, vibration {self.vibration}, {self.sighting} "
                f"sightings [{lms}]; {moves}")


def _loguniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def draw_operation(seed: int, *, grade: str | None = None, vibration: str | None = None,
                   loss: str | None = None, sighting: str | None = None,
                   rate_hz: float = 100.0) -> Operation:
    """The operation of `seed`; kinds not given are drawn too. Each part has its own random stream
    (kinds, timeline, site, landmarks, loss), so forcing a kind changes nothing else: the twin of
    an operation with another loss or vibration is the same operation."""
    streams = [np.random.default_rng([seed, 1700 + k]) for k in range(5)]
    kinds_rng, rng, site, marks, lossy = streams
    drawn = [str(kinds_rng.choice(kinds)) for kinds in (GRADES, VIBRATIONS, LOSSES, SIGHTINGS)]
    given = (grade, vibration, loss, sighting)
    grade, vibration, loss, sighting = (g if g is not None else d for g, d in zip(given, drawn, strict=True))
    taxi_s = rng.uniform(10.0, 30.0)
    phases = [Phase("taxi", taxi_s, rng.uniform(-120.0, 120.0), rng.uniform(1.5, 5.0) * taxi_s)]
    n_rests = int(rng.integers(2, 5))
    for k in range(n_rests):
        phases.append(Phase("rest", rng.uniform(60.0, 300.0)))
        if k == n_rests - 1:
            break
        move = rng.choice(["turn", "drive", "turn+drive"], p=[0.45, 0.3, 0.25])
        if "turn" in move:
            angle = rng.uniform(5.0, 180.0) * rng.choice([-1.0, 1.0])
            phases.append(Phase("turn", max(4.0, abs(angle) / 15.0 * rng.uniform(1.0, 3.0)), angle))
        if "drive" in move:
            t = rng.uniform(10.0, 60.0)  # cruising at 0.8-4 m/s, 150 m at most
            phases.append(Phase("drive", t, rng.uniform(-60.0, 60.0) * (rng.random() < 0.4),
                                min(150.0, rng.uniform(0.8, 4.0) * (t - _edge_s(t)))))
    if rng.random() < 0.7:  # drive off; else the log ends at rest
        off_s = rng.uniform(4.0, 10.0)
        phases.append(Phase("drive_off", off_s, 0.0, rng.uniform(1.5, 5.0) * off_s))

    rests = [i for i, p in enumerate(phases) if p.kind == "rest"]
    landmarks = []
    for j in range(int(marks.integers(1, 4))):
        ranged = marks.random() < 0.5
        rest = int(marks.integers(0, n_rests))
        landmarks.append(LandmarkPlan(
            name=f"lm{j}", distance_m=marks.uniform(2e3, 8e3), azimuth_deg=marks.uniform(0.0, 360.0),
            height_m=marks.uniform(-20.0, 150.0), sigma_bearing_deg=_loguniform(marks, 0.005, 0.1),
            sigma_range_m=marks.uniform(1.0, 5.0) if ranged else None,
            rest=0 if sighting == "configured" else rest, at_fraction=marks.uniform(0.0, 1.0)))
    fraction, burst = lossy.uniform(0.005, 0.2), lossy.uniform(2.0, 40.0)
    outages = []
    for _ in range(int(lossy.integers(1, 4))):
        i = int(lossy.choice(rests)) if lossy.random() < 0.75 else int(lossy.integers(0, len(phases)))
        span = phases[i].duration_s - (12.0 if phases[i].kind == "rest" else 2.0)
        d, at = lossy.uniform(2.0, 60.0), lossy.uniform(0.0, 1.0)
        if span >= 3.0:
            outages.append((i, at, min(d, 0.5 * span)))
    return Operation(
        seed=seed, grade=grade, vibration=vibration, loss=loss, sighting=sighting, rate_hz=rate_hz,
        lat_deg=site.uniform(-70.0, 70.0), lon_deg=site.uniform(-180.0, 180.0),
        alt_m=site.uniform(0.0, 2000.0), heading_deg=site.uniform(0.0, 360.0),
        roll_deg=site.uniform(-5.0, 5.0), pitch_deg=site.uniform(-5.0, 5.0),
        phases=tuple(phases), landmarks=tuple(landmarks),
        loss_fraction=fraction if loss in ("random", "bursty") else 0.0,
        mean_burst=burst if loss == "bursty" else 1.0, outages=tuple(outages) if loss == "outage" else ())


# ----------------------------------------------------------------------------- kinematics


def _smooth(u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """S(u) = u - sin(2 pi u) / (2 pi) and its first two derivatives."""
    w = 2.0 * np.pi * u
    return u - np.sin(w) / (2.0 * np.pi), 1.0 - np.cos(w), 2.0 * np.pi * np.sin(w)


def _edge_s(duration_s: float) -> float:
    """How long a drive takes to reach its cruising speed, and to stop from it."""
    return min(4.0, max(2.0, 0.25 * duration_s))


def _speed_envelope(t_s: np.ndarray, total_s: float, edge_s: float) -> tuple[np.ndarray, np.ndarray]:
    """r(t) from 0 to 1 over the first edge_s (raised cosine), 1, back to 0 over the last edge_s;
    and dr/dt. Zero rate and acceleration at both ends."""
    k = np.pi / edge_s
    rise, fall = t_s < edge_s, t_s > total_s - edge_s
    r = np.ones_like(t_s)
    dr = np.zeros_like(t_s)
    r[rise], dr[rise] = 0.5 * (1.0 - np.cos(k * t_s[rise])), 0.5 * k * np.sin(k * t_s[rise])
    tau = total_s - t_s[fall]
    r[fall], dr[fall] = 0.5 * (1.0 - np.cos(k * tau)), -0.5 * k * np.sin(k * tau)
    return r, dr


def _profile(p: Phase, n: int, rate_hz: float, h0_rad: float):
    """Speed, along-track acceleration, yaw and yaw rate over the n samples of phase p.

    A drive accelerates to its cruising speed over edge_s, cruises and brakes over edge_s (raised
    cosines); a taxi is a drive whose start is before the log (it begins under way), a drive-off
    one whose end is after it. Heading changes follow S(u); a driver weaves (+-WEAVE_RAD every
    WEAVE_PERIOD_S, in proportion to the speed, so the weave stops with the vehicle)."""
    u = np.arange(n) / n
    duration = n / rate_hz
    zero = np.zeros(n)
    if p.kind == "rest":
        return zero, zero, np.full(n, h0_rad), zero
    s, ds, _ = _smooth(u)
    turn = p.turn_deg * DEG
    yaw, yaw_rate = h0_rad + turn * s, turn * ds / duration
    if p.kind == "turn":
        return zero, zero, yaw, yaw_rate
    edge = _edge_s(duration)
    t = u * duration
    if p.kind == "taxi":
        t, total = t + edge, duration + edge
    elif p.kind == "drive_off":
        total = duration + 2.0 * edge + 1.0
    else:
        total = duration
    cruise = p.distance_m / max(duration - edge, 1.0)
    r, dr = _speed_envelope(t, total, edge)
    wave = 2.0 * np.pi * t / WEAVE_PERIOD_S
    yaw = yaw + WEAVE_RAD * r * np.sin(wave)
    yaw_rate = yaw_rate + WEAVE_RAD * (dr * np.sin(wave) + r * np.cos(wave) * 2.0 * np.pi / WEAVE_PERIOD_S)
    return cruise * r, cruise * dr, yaw, yaw_rate


def _cumtrapz(y: np.ndarray, dt: float) -> np.ndarray:
    out = np.zeros_like(y)
    np.cumsum(0.5 * dt * (y[1:] + y[:-1]), out=out[1:])
    return out


def _body_from_level(roll_rad: float, pitch_rad: float) -> np.ndarray:
    """C_n^b for yaw 0 (ZYX Euler): the transpose of R_y(pitch) R_x(roll)."""
    cr, sr, cp, sp = math.cos(roll_rad), math.sin(roll_rad), math.cos(pitch_rad), math.sin(pitch_rad)
    c_bn = np.array([[cp, sp * sr, sp * cr], [0.0, cr, -sr], [-sp, cp * sr, cp * cr]])
    return c_bn.T


@dataclass
class Kinematics:
    t_s: np.ndarray
    lat_rad: np.ndarray
    lon_rad: np.ndarray
    yaw_rad: np.ndarray
    omega_b_rad_s: np.ndarray  # (N, 3) ideal gyro
    f_b_m_s2: np.ndarray  # (N, 3) ideal accelerometer
    phase_rows: list[tuple[int, int]]  # sample range of each phase
    speed_m_s: np.ndarray
    yaw_rate_rad_s: np.ndarray


def kinematics(op: Operation) -> Kinematics:
    """What an ideal IMU on the vehicle reads, and where the vehicle is, at every logged sample."""
    rate = op.rate_hz
    counts = [max(1, round(p.duration_s * rate)) for p in op.phases]
    rows, start = [], 0
    for n in counts:
        rows.append((start, start + n))
        start += n
    heading0 = op.heading_deg * DEG - sum(p.turn_deg for p in op.phases[:1]) * DEG  # taxi ends on it
    parts, h = [], heading0
    for p, n in zip(op.phases, counts, strict=True):
        parts.append(_profile(p, n, rate, h))
        h += p.turn_deg * DEG
    speed, accel, yaw, yaw_rate = (np.concatenate([q[i] for q in parts]) for i in range(4))
    n = speed.shape[0]
    dt = 1.0 / rate
    t_s = BOOT_S + np.arange(n) * dt
    cy, sy, zero = np.cos(yaw), np.sin(yaw), np.zeros(n)
    v = np.stack((speed * cy, speed * sy, zero))
    a = np.stack((accel * cy - speed * yaw_rate * sy, accel * sy + speed * yaw_rate * cy, zero))
    h_m = op.alt_m
    lat0, lon0 = op.lat_deg * DEG, op.lon_deg * DEG
    first_rest = rows[next(i for i, p in enumerate(op.phases) if p.kind == "rest")][0]
    r_n0, _ = radii_m(lat0)
    north = _cumtrapz(v[0], dt)
    lat = lat0 + (north - north[first_rest]) / (r_n0 + h_m)
    r_n, r_e = radii_m(lat)
    east = _cumtrapz(v[1] / ((r_e + h_m) * np.cos(lat)), dt)
    lon = lon0 + east - east[first_rest]
    w_ie = np.stack((EARTH_RATE_RAD_S * np.cos(lat), zero, -EARTH_RATE_RAD_S * np.sin(lat)))
    w_en = np.stack((v[1] / (r_e + h_m), -v[0] / (r_n + h_m), -v[1] * np.tan(lat) / (r_e + h_m)))
    w_in = w_ie + w_en
    cor = w_in + w_ie  # 2 omega_ie + omega_en
    f_n = a + np.stack((cor[1] * v[2] - cor[2] * v[1], cor[2] * v[0] - cor[0] * v[2],
                        cor[0] * v[1] - cor[1] * v[0]))
    f_n[2] -= np.asarray(normal_gravity_m_s2(lat, np.full(n, h_m)), dtype=float)
    w_in[2] += yaw_rate
    m = _body_from_level(op.roll_deg * DEG, op.pitch_deg * DEG)

    def body(x):  # C_n^b x = M R_z(psi)^T x
        return (m @ np.stack((cy * x[0] + sy * x[1], -sy * x[0] + cy * x[1], x[2]))).T

    return Kinematics(t_s, lat, lon, yaw, body(w_in), body(f_n), rows, speed, yaw_rate)


# ----------------------------------------------------------------------------- vibration, loss


def _wander(rng: np.random.Generator, t_s: np.ndarray, periods_s=(20.0, 200.0)) -> np.ndarray:
    """A slow random process of unit rms: a few sinusoids of random period and phase."""
    out = np.zeros_like(t_s)
    for _ in range(4):
        out += np.sin(2.0 * np.pi * t_s / rng.uniform(*periods_s) + rng.uniform(0, 2.0 * np.pi))
    return out / math.sqrt(2.0)


def vibration_rows(kind: str, t_s: np.ndarray, rate_hz: float, rng: np.random.Generator) -> np.ndarray:
    """(N, 6) zero-mean vibration: gyro x, y, z (rad/s), accel x, y, z (m/s^2)."""
    n = t_s.shape[0]
    out = np.zeros((n, 6))
    if kind == "tones":
        for _ in range(int(rng.integers(1, 3))):
            f0 = rng.uniform(37.0, 43.0)
            freq = f0 + 0.03 * _wander(rng, t_s)  # engine speed drifts a little
            phase = 2.0 * np.pi * np.cumsum(freq) / rate_hz
            amp = 1.0 + 0.15 * _wander(rng, t_s)  # and so does the amplitude
            gyro = [rng.uniform(0.002, 0.03) for _ in range(3)]
            acc = [rng.uniform(0.2, 2.0) for _ in range(3)]
            for k, a in enumerate(gyro + acc):
                out[:, k] += a * amp * np.sin(phase + rng.uniform(0.0, 2.0 * np.pi))
    elif kind == "broadband":
        rms = np.array([_loguniform(rng, 3e-4, 3e-3)] * 3 + [rng.uniform(0.1, 0.8)] * 3)
        out = _high_passed(rng, n, rate_hz, rng.uniform(10.0, 25.0)) * rms
    elif kind != "off":
        raise ValueError(f"unknown vibration {kind!r}")
    return out


def _high_passed(rng: np.random.Generator, n: int, rate_hz: float, f_lo_hz: float) -> np.ndarray:
    """(n, 6) Gaussian noise of unit rms per column, flat from f_lo_hz to the Nyquist frequency."""
    spec = np.fft.rfft(rng.standard_normal((n, 6)), axis=0)
    spec[np.fft.rfftfreq(n, 1.0 / rate_hz) < f_lo_hz] = 0.0
    noise = np.fft.irfft(spec, n, axis=0)
    return noise / noise.std(axis=0)


def ride_rows(kin: Kinematics, op: Operation, rng: np.random.Generator) -> np.ndarray:
    """(N, 6) the shaking of a moving vehicle: zero at rest, full from 0.5 m/s or 0.1 rad/s on;
    its mean over each motion phase is removed, so it integrates to nothing over the phase."""
    n = kin.t_s.shape[0]
    env = np.clip(np.maximum(kin.speed_m_s / 0.5, np.abs(kin.yaw_rate_rad_s) / 0.1), 0.0, 1.0)
    rms = np.array([rng.uniform(0.002, 0.01)] * 3 + [rng.uniform(0.05, 0.3)] * 3)
    out = _high_passed(rng, n, op.rate_hz, 10.0) * rms * env[:, None]
    for p, (a, b) in zip(op.phases, kin.phase_rows, strict=True):
        if p.kind != "rest":
            out[a:b] -= out[a:b].mean(axis=0)
    return out


def kept_mask(op: Operation, kin: Kinematics, rng: np.random.Generator) -> np.ndarray:
    """Which samples (frames) arrive."""
    n = kin.t_s.shape[0]
    keep = np.ones(n, bool)
    if op.loss == "random":
        keep = rng.random(n) >= op.loss_fraction
    elif op.loss == "bursty":
        chain = GilbertElliott(op.loss_fraction, op.mean_burst, rng)
        u = rng.random(n)
        keep = np.array([not chain.lost(x) for x in u.tolist()])
    elif op.loss == "outage":
        for i, at, dur in op.outages:
            a, b = kin.phase_rows[i]
            margin = round((6.0 if op.phases[i].kind == "rest" else 1.0) * op.rate_hz)
            length = round(dur * op.rate_hz)
            lo = a + margin + round(at * max(0, b - a - 2 * margin - length))
            keep[lo:lo + length] = False
    return keep


# ----------------------------------------------------------------------------- the simulation


@dataclass(frozen=True)
class TruthRest:
    index: int
    t_start_s: float
    t_end_s: float  # time of the first sample after it
    lat_deg: float
    lon_deg: float
    heading_deg: float


@dataclass(frozen=True)
class LiveSighting:
    t_s: float  # IMU time at which it is given (after the rest was acquired)
    t_last_s: float  # the latest it may still be given (the rest's end, less a margin)
    landmark: Landmark
    rest: int


@dataclass
class OperationSim:
    op: Operation
    t_s: np.ndarray  # kept samples only
    omega_b_rad_s: np.ndarray
    f_b_m_s2: np.ndarray
    rests: list[TruthRest]
    settings: PipelineSettings
    live: list[LiveSighting]
    lost: int
    samples: int


def _ecef_m(lat_deg: float, lon_deg: float, h_m: float) -> np.ndarray:
    lat, lon = lat_deg * DEG, lon_deg * DEG
    n = WGS84_A_M / math.sqrt(1.0 - WGS84_E2 * math.sin(lat) ** 2)
    return np.array([(n + h_m) * math.cos(lat) * math.cos(lon), (n + h_m) * math.cos(lat) * math.sin(lon),
                     (n * (1.0 - WGS84_E2) + h_m) * math.sin(lat)])


def configured_bias(grade_name: str) -> tuple[float, float]:
    """What a user with the datasheet configures: turn-on bias and in-run drift, root-sum-square."""
    g = imu_grade(grade_name)
    return (math.hypot(g.gyro_bias_deg_h, gm_sigma_from_bias_instability(g.gyro_bias_instability_deg_h)),
            math.hypot(g.accel_bias_mg, gm_sigma_from_bias_instability(g.accel_bias_instability_mg)))


def simulate_operation(op: Operation) -> OperationSim:
    kin = kinematics(op)
    n = kin.t_s.shape[0]
    vib_rng, ride_rng, noise, lossy = (np.random.default_rng([op.seed, 1710 + k]) for k in range(4))
    # the grade's sensor errors of this seed: the same seed standing still, less M omega_true
    still = simulate(Scenario(op.lat_deg, op.lon_deg, op.alt_m, op.heading_deg, op.roll_deg, op.pitch_deg,
                              stationary_s=n / op.rate_hz, boot_s=BOOT_S), imu_grade(op.grade), op.rate_hz,
                     op.seed)
    assert still.t_s.shape[0] == n and np.allclose(still.t_s, kin.t_s)
    m_g, m_a = still.errors.gyro_matrix, still.errors.accel_matrix
    err_w = still.omega_b_rad_s - still.omega_true_b_rad_s @ m_g.T
    err_f = still.f_b_m_s2 - still.f_true_b_m_s2 @ m_a.T
    vib = vibration_rows(op.vibration, kin.t_s, op.rate_hz, vib_rng) + ride_rows(kin, op, ride_rng)
    omega = (kin.omega_b_rad_s + vib[:, :3]) @ m_g.T + err_w
    f = (kin.f_b_m_s2 + vib[:, 3:]) @ m_a.T + err_f

    rests = []
    for p, (a, b) in zip(op.phases, kin.phase_rows, strict=True):
        if p.kind == "rest":
            rests.append(TruthRest(len(rests), float(kin.t_s[a]), BOOT_S + b / op.rate_hz,
                                   float(kin.lat_rad[a] / DEG), float(kin.lon_rad[a] / DEG),
                                   float(kin.yaw_rad[a] / DEG % 360.0)))
    configured, live = [], []
    for lp in op.landmarks:
        rest = rests[lp.rest]
        g = GEOD.Direct(rest.lat_deg, rest.lon_deg, lp.azimuth_deg, lp.distance_m)
        alt = op.alt_m + lp.height_m
        azimuth = GEOD.Inverse(rest.lat_deg, rest.lon_deg, g["lat2"], g["lon2"])["azi1"]
        bearing = (azimuth - rest.heading_deg) * DEG + noise.normal(0.0, lp.sigma_bearing_deg * DEG)
        bearing = (bearing + math.pi) % (2.0 * math.pi) - math.pi
        rng_m = sig_r = None
        if lp.sigma_range_m is not None:
            slant = float(np.linalg.norm(_ecef_m(g["lat2"], g["lon2"], alt)
                                         - _ecef_m(rest.lat_deg, rest.lon_deg, op.alt_m)))
            rng_m, sig_r = slant + noise.normal(0.0, lp.sigma_range_m), lp.sigma_range_m
        lm = Landmark(lp.name, g["lat2"] * DEG, g["lon2"] * DEG, bearing, lp.sigma_bearing_deg * DEG,
                      alt_m=alt, range_m=rng_m, sigma_range_m=sig_r)
        if op.sighting == "configured":
            configured.append(lm)
        else:  # after the rest was acquired (settle, trim and a margin) and before it ends
            lo, hi = rest.t_start_s + 5.0, rest.t_end_s - 5.0
            live.append(LiveSighting(lo + lp.at_fraction * (hi - lo), hi, lm, lp.rest))
    gyro_bias, accel_bias = configured_bias(op.grade)
    g = imu_grade(op.grade)  # the rest of the datasheet: bias instability, scale factors
    settings = PipelineSettings(gyro_bias_deg_h=gyro_bias, accel_bias_mg=accel_bias,
                                gyro_bias_instability_deg_h=g.gyro_bias_instability_deg_h,
                                gyro_scale_ppm=g.gyro_scale_ppm, accel_scale_ppm=g.accel_scale_ppm,
                                landmarks=tuple(configured), alt_m=op.alt_m, estimate=EstimateSettings())
    keep = kept_mask(op, kin, lossy)
    return OperationSim(op, kin.t_s[keep], omega[keep], f[keep], rests, settings,
                        sorted(live, key=lambda s: s.t_s), int(n - np.count_nonzero(keep)), n)


# ----------------------------------------------------------------------------- running, measuring


@dataclass(frozen=True)
class FixRecord:
    """One published fix against the truth of the rest it describes (NaN where unknown)."""

    seed: int
    rest: int  # truth rest index, -1: the fix's span is not inside one true rest
    number: int  # running number of the fix within the operation
    final: bool
    valid: bool
    t_end_s: float
    north_m: float
    east_m: float  # NaN without a longitude
    heading_err_deg: float
    sigma_north_m: float
    sigma_east_m: float
    corr: float
    sigma_heading_deg: float
    mahalanobis: float  # of (north, east) with the fix's covariance; |north| / sigma without longitude
    z_heading: float
    landmarks_used: tuple[str, ...]
    alignment: str
    reason: str

    def describe(self) -> str:
        pos = (f"N {self.north_m:+.1f} m (sigma {self.sigma_north_m:.3g})"
               + (f", E {self.east_m:+.1f} m (sigma {self.sigma_east_m:.3g}, corr {self.corr:+.2f})"
                  if math.isfinite(self.east_m) else ", no longitude"))
        return (f"fix #{self.number} of rest {self.rest} at t={self.t_end_s:.1f} s "
                f"({'final' if self.final else 'interim'}, {'VALID' if self.valid else 'invalid'}, "
                f"{self.alignment}, landmarks {list(self.landmarks_used)}): {pos}: "
                f"{self.mahalanobis:.2f} sigma; "
                f"heading {self.heading_err_deg:+.3f} deg (sigma {self.sigma_heading_deg:.3g}): "
                f"{abs(self.z_heading):.2f} sigma")


@dataclass
class OperationRun:
    sim: OperationSim
    fixes: list[FixRecord]
    segments: list[SegmentEnded]
    refused: list[str] = field(default_factory=list)  # live sightings the pipeline refused


def _finite(x) -> bool:
    return x is not None and math.isfinite(x)


def measure(fix, rests: list[TruthRest], seed: int, number: int, final: bool) -> FixRecord:
    inside = [r for r in rests if r.t_start_s - SPAN_TOLERANCE_S <= fix.t_start_s
              and fix.t_end_s <= r.t_end_s + SPAN_TOLERANCE_S]
    mid = 0.5 * (fix.t_start_s + fix.t_end_s)
    truth = inside[0] if inside else min(rests, key=lambda r: abs(0.5 * (r.t_start_s + r.t_end_s) - mid))
    if fix.lon_deg is not None:
        g = GEOD.Inverse(truth.lat_deg, truth.lon_deg, fix.lat_deg, fix.lon_deg)
        north, east = g["s12"] * math.cos(g["azi1"] * DEG), g["s12"] * math.sin(g["azi1"] * DEG)
    else:
        g = GEOD.Inverse(truth.lat_deg, truth.lon_deg, fix.lat_deg, truth.lon_deg)
        north, east = math.copysign(g["s12"], fix.lat_deg - truth.lat_deg), math.nan
    sn = fix.sigma_north_m
    se = fix.sigma_east_m if fix.sigma_east_m is not None else math.nan
    rho = fix.corr_north_east if fix.corr_north_east is not None else math.nan
    if math.isfinite(east) and _finite(sn) and _finite(se) and math.isfinite(rho):
        cov = np.array([[sn * sn, rho * sn * se], [rho * sn * se, se * se]])
        x = np.array([north, east])
        try:
            d = float(math.sqrt(max(0.0, x @ np.linalg.solve(cov, x))))
        except np.linalg.LinAlgError:
            d = math.inf
    else:
        d = abs(north) / sn if _finite(sn) and sn > 0 else math.nan
    dh = (fix.heading_deg - truth.heading_deg + 180.0) % 360.0 - 180.0
    sh = fix.sigma_heading_deg
    return FixRecord(seed, truth.index if inside else -1, number, final, fix.valid, fix.t_end_s, north, east,
                     dh, sn, se, rho, sh, d, dh / sh if _finite(sh) and sh > 0 else math.nan,
                     tuple(fix.landmarks_used or ()), fix.alignment, fix.reason)


def run_operation(sim: OperationSim, chunk_s: tuple[float, float] = (0.3, 1.2)) -> OperationRun:
    """Feed the kept samples to a live Pipeline in batches of random length (as the ingestion
    hands them over), give the live sightings when their time has come and the pipeline is at
    rest, and measure every fix it publishes."""
    op = sim.op
    rng = np.random.default_rng([op.seed, 1703])
    pipe = Pipeline(sim.settings)
    t, w, f = sim.t_s, sim.omega_b_rad_s, sim.f_b_m_s2
    pending = list(sim.live)
    events, refused = [], []
    i, n = 0, t.shape[0]
    while i < n:
        k = max(1, round(rng.uniform(*chunk_s) * op.rate_hz))
        events += pipe.feed(ImuBatch(t[i:i + k], w[i:i + k], f[i:i + k]))
        i += k
        now = float(t[min(i, n) - 1])
        while pending and now >= pending[0].t_s:
            s = pending[0]
            if pipe.state in ("collecting", "fixed"):
                got, why = pipe.add_sighting(s.landmark)
                events += got
                if why is not None:
                    refused.append(f"{s.landmark.name} at {now:.1f} s: {why}")
                pending.pop(0)
            elif now > s.t_last_s:
                refused.append(f"{s.landmark.name}: not at rest ({pipe.state}) in rest {s.rest}")
                pending.pop(0)
            else:
                break
    events += pipe.finish()
    refused += [f"{s.landmark.name}: never given (log ended)" for s in pending]
    fixes = [measure(e.fix, sim.rests, op.seed, j, e.final)
             for j, e in enumerate(e for e in events if isinstance(e, FixUpdate))]
    return OperationRun(sim, fixes, [e for e in events if isinstance(e, SegmentEnded)], refused)


def check_operation(run: OperationRun) -> list[str]:
    """Every violation of the honesty property in this operation, one line each."""
    op, rests = run.sim.op, run.sim.rests
    out = []
    for r in run.fixes:
        if r.rest < 0:
            out.append(f"{r.describe()}: its span is not inside one true rest")
        if not r.valid:
            continue
        if not (r.mahalanobis <= SIGMA_BOUND):
            out.append(f"valid {r.describe()}: position beyond {SIGMA_BOUND:g} sigma")
        if not (abs(r.z_heading) <= SIGMA_BOUND):
            out.append(f"valid {r.describe()}: heading beyond {SIGMA_BOUND:g} sigma")
    segs = [s for s in run.segments if s.rest_end_t_s - s.rest_start_t_s >= SHORT_REST_S]
    if len(segs) != len(rests):
        out.append(f"{len(segs)} rests detected for {len(rests)} simulated: "
                   + ", ".join(f"{s.rest_start_t_s:.1f}-{s.rest_end_t_s:.1f} s ({s.cause})" for s in segs)
                   + " vs truth " + ", ".join(f"{r.t_start_s:.1f}-{r.t_end_s:.1f} s" for r in rests))
    else:
        last_t = float(run.sim.t_s[-1])
        for s, r in zip(segs, rests, strict=True):
            end = min(r.t_end_s, last_t)
            off_s = max(abs(s.rest_start_t_s - r.t_start_s), abs(s.rest_end_t_s - end))
            if off_s > SPAN_TOLERANCE_S:
                out.append(f"rest {r.index} detected {s.rest_start_t_s:.1f}-{s.rest_end_t_s:.1f} s "
                           f"({s.cause}), truth {r.t_start_s:.1f}-{end:.1f} s")
    return [f"{op.label()}\n    {line}" for line in out]


# ----------------------------------------------------------------------------- coverage

CHI2_2_LEVELS = (1.0 - math.exp(-0.5), 1.0 - math.exp(-2.0))  # P(chi2(2) <= 1), P(<= 4): 39.3 %, 86.5 %


def coverage(records: list[FixRecord]) -> dict:
    """1- and 2-sigma coverage of a set of fixes (those with finite sigmas).

    per_axis: each fix's north, east (if it has a longitude) and heading error, each divided by
    its own marginal 1-sigma, pooled: a share within 1 and 2 of 68.3 % and 95.4 % is honest.
    Marginals are exactly normal whatever the correlation, so the familiar levels hold per axis.
    chi2_2d: the Mahalanobis distance of (north, east) against the fix's covariance, within 1 and
    2: honest is 39.3 % and 86.5 % (chi-square with 2 degrees of freedom), fixes with longitude only.
    """
    axes = []
    d2 = []
    for r in records:
        for err, sig in ((r.north_m, r.sigma_north_m), (r.east_m, r.sigma_east_m),
                         (r.heading_err_deg, r.sigma_heading_deg)):
            if math.isfinite(err) and _finite(sig) and sig > 0:
                axes.append(abs(err) / sig)
        if math.isfinite(r.east_m) and math.isfinite(r.mahalanobis) and _finite(r.sigma_east_m):
            d2.append(r.mahalanobis)
    a, d = np.array(axes), np.array(d2)
    share = lambda x, k: float(np.mean(x <= k)) if x.size else math.nan  # noqa: E731
    return {"axes": int(a.size), "axis_1sigma": share(a, 1.0), "axis_2sigma": share(a, 2.0),
            "fixes_2d": int(d.size), "chi2_1sigma": share(d, 1.0), "chi2_2sigma": share(d, 2.0)}


def as_dict(record: FixRecord) -> dict:
    return dataclasses.asdict(record)


# ----------------------------------------------------------------------------- many at once


@dataclass(frozen=True)
class Case:
    """One operation to run: the seed, and the kinds it is forced to (None: drawn)."""

    seed: int
    grade: str | None = None
    vibration: str | None = None
    loss: str | None = None
    sighting: str | None = None


@dataclass
class Outcome:
    op: Operation
    fixes: list[FixRecord]
    failures: list[str]  # check_operation's lines
    refused: list[str]
    lost_fraction: float
    seconds: float  # simulate + run, wall clock


def evaluate(case: Case) -> Outcome:
    import time

    t0 = time.perf_counter()
    op = draw_operation(case.seed, grade=case.grade, vibration=case.vibration, loss=case.loss,
                        sighting=case.sighting)
    sim = simulate_operation(op)
    run = run_operation(sim)
    return Outcome(op, run.fixes, check_operation(run), run.refused, sim.lost / sim.samples,
                   time.perf_counter() - t0)


SPLIT_WORDS = ("rests detected for", "detected ")  # check_operation's words for a rest split or off


def split_without_loss(outcome: Outcome) -> bool | None:
    """For an operation whose rests came out split or off the truth: does its lossless twin (the
    same operation, samples and vibration, nothing lost) too? None if it had no loss to take away.
    False means the rest was split by loss alone."""
    op = outcome.op
    if op.loss == "none":
        return None
    twin = evaluate(Case(op.seed, op.grade, op.vibration, "none", op.sighting))
    return any(w in line for line in twin.failures for w in SPLIT_WORDS)


def evaluate_all(cases: list[Case], processes: int = 2) -> list[Outcome]:
    """Every case, over `processes` worker processes (1: in this one), in the order given."""
    if processes <= 1:
        return [evaluate(c) for c in cases]
    import multiprocessing

    with multiprocessing.get_context("fork").Pool(processes) as pool:
        return pool.map(evaluate, cases, chunksize=1)
