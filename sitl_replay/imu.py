"""IMU error model (bias, noise, Gauss-Markov drift, scale, misalignment, vibration, temperature), simulate().

Turns a Scenario's exact kinematics into what a real IMU of a given grade reads, seeded and vectorised.

API (SI units and radians unless a name says otherwise):
    simulate(scenario, imu, rate_hz, seed, *, vibration=None, temperature=None,
             gyro_cal_window_s=None) -> SimResult
        imu: an ImuGrade (sitl_replay.grades.grade("navigation", gyro_bias_deg_h=0.01) ...).
    SimResult fields (logged samples only, i.e. from the log start on; N rows):
        t_s (N,) IMU clock, s since boot;  time_usec int64 (N,) the same in microseconds
        omega_b_rad_s (N, 3), f_b_m_s2 (N, 3): the sensor's readings, errors included, before
            message quantization and before any autopilot gyro calibration
        omega_true_b_rad_s, f_true_b_m_s2 (N, 3): error-free readings (closed-form truth)
        omega_nb_b_rad_s (N, 3): true body rate relative to the local level frame (ATTITUDE)
        lat_rad, lon_rad, alt_m, roll_rad, pitch_rad, yaw_rad (N,), v_ned_m_s (N, 3)
        temperature_c (N,)
        phases: tuple[Phase, ...] (boot rest first, logged=False), errors: DrawnErrors,
        gyro_cal_offsets_rad_s (3,): what ArduPilot's boot calibration would store
        truth: JSON-ready dict (scenario, phases, stationary segments, drawn errors, grade)
    Vibration(frequency_hz, accel_amplitude_m_s2, gyro_amplitude_rad_s, harmonics=(1.0,))
    Temperature(start_c=35, final_c=35, tau_s=300, reference_c=35)
    draw_errors(imu, seed, vibration=None) -> DrawnErrors   (the seed's turn-on realisation)
    gauss_markov(innovations, a, x0) -> array               (first-order GM, chunked recursion)

Sensor equation per sample k (body axes; the usual IMU error model, e.g. Groves, Principles of
GNSS, Inertial, and Multisensor Integrated Navigation Systems, 2nd ed., sec. 4.4.6):
    omega_k = M_g (omega_true_k + vib_gyro_k) + b_g + gm_g_k + k_g (T_k - T_ref) + n_g_k
    f_k     = M_a (f_true_k + vib_accel_k)   + b_a + gm_a_k + k_a (T_k - T_ref) + n_a_k
M = I + diag(scale) + off-diagonal misalignment (one fixed 3x3 per sensor from the seed);
b: constant turn-on bias ~ N(0, sigma^2); n: white noise, per-sample sigma = N sqrt(rate) for a
noise density N (ARW or VRW in SI per sqrt(Hz)); gm: Gauss-Markov with stationary sigma set so
its Allan-deviation peak is 0.664 B (bias instability B, IEEE Std 952).
Random draws use independent numpy streams keyed by (seed, purpose), so changing the duration
does not change the drawn biases, and the same seed always gives the same numbers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from companion.nav.constants import STANDARD_GRAVITY_M_S2
from sitl_replay.grades import ImuGrade, gm_sigma_from_bias_instability
from sitl_replay.scenario import BOOT, STATIONARY, Phase, Scenario, trajectory

DEG = math.pi / 180.0
DEG_H_TO_RAD_S = DEG / 3600.0
DEG_RTH_TO_RAD_S_RTHZ = DEG / 60.0  # deg/sqrt(h) -> rad/s/sqrt(Hz) (= rad/sqrt(s))
M_S_RTH_TO_M_S2_RTHZ = 1.0 / 60.0  # m/s/sqrt(h) -> m/s^2/sqrt(Hz)
MG_TO_M_S2 = 1e-3 * STANDARD_GRAVITY_M_S2
PPM = 1e-6
MRAD = 1e-3

# Stream tags for np.random.default_rng([seed, tag]): one independent stream per purpose.
_TAG_TURN_ON = 1
_TAG_WHITE = 2
_TAG_GM = 3
_TAG_VIBRATION = 4

# Keep a^-L <= exp(_GM_CHUNK_LOG) inside one chunk of the closed-form GM recursion.
_GM_CHUNK_LOG = 40.0
_GM_MAX_CHUNK = 1 << 16


@dataclass(frozen=True)
class Vibration:
    """Engine/rotor vibration: zero-mean sinusoids at f and its harmonics, linear and angular.

    Amplitudes are per body axis (x, y, z) at the fundamental; harmonics[i] scales harmonic i+1.
    Phases per axis and harmonic are drawn from the seed. Applies to every sample (engine on).
    """

    frequency_hz: float
    accel_amplitude_m_s2: tuple[float, float, float] = (0.5, 0.5, 1.0)
    gyro_amplitude_rad_s: tuple[float, float, float] = (0.005, 0.005, 0.002)
    harmonics: tuple[float, ...] = (1.0,)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.frequency_hz) and 0 < self.frequency_hz <= 10000):
            raise ValueError(f"vibration frequency must be in (0, 10000] Hz, got {self.frequency_hz}")
        for label, amps in (("accel", self.accel_amplitude_m_s2), ("gyro", self.gyro_amplitude_rad_s)):
            if len(amps) != 3 or not all(math.isfinite(a) and a >= 0 for a in amps):
                raise ValueError(f"vibration {label} amplitudes must be three numbers >= 0")
        if not 1 <= len(self.harmonics) <= 8 or not all(math.isfinite(h) and h >= 0 for h in self.harmonics):
            raise ValueError("vibration harmonics must be 1..8 relative amplitudes >= 0")

    def as_dict(self) -> dict:
        return {
            "frequency_hz": self.frequency_hz,
            "accel_amplitude_m_s2": list(self.accel_amplitude_m_s2),
            "gyro_amplitude_rad_s": list(self.gyro_amplitude_rad_s),
            "harmonics": list(self.harmonics),
        }


@dataclass(frozen=True)
class Temperature:
    """Sensor temperature: first-order warm-up from start_c toward final_c (time constant tau_s).

    reference_c is the temperature at which the turn-on biases hold; the bias temperature
    coefficients (grade) act on T - reference_c.
    """

    start_c: float = 35.0
    final_c: float = 35.0
    tau_s: float = 300.0
    reference_c: float = 35.0

    def __post_init__(self) -> None:
        for name in ("start_c", "final_c", "reference_c"):
            v = getattr(self, name)
            if not (math.isfinite(v) and -60.0 <= v <= 125.0):
                raise ValueError(f"temperature {name} must be in [-60, 125] degC, got {v}")
        if not (math.isfinite(self.tau_s) and self.tau_s > 0):
            raise ValueError(f"temperature tau_s must be > 0, got {self.tau_s}")

    def at(self, t_s: np.ndarray) -> np.ndarray:
        return self.final_c + (self.start_c - self.final_c) * np.exp(-np.asarray(t_s) / self.tau_s)

    def as_dict(self) -> dict:
        return {
            "start_c": self.start_c,
            "final_c": self.final_c,
            "tau_s": self.tau_s,
            "reference_c": self.reference_c,
        }


@dataclass(frozen=True)
class DrawnErrors:
    """One seed's realisation of the error model, SI units (rad/s, m/s^2)."""

    gyro_bias_rad_s: np.ndarray  # (3,)
    accel_bias_m_s2: np.ndarray  # (3,)
    gyro_matrix: np.ndarray  # (3, 3) M_g = I + scale + misalignment
    accel_matrix: np.ndarray  # (3, 3)
    gyro_temp_coeff_rad_s_per_c: np.ndarray  # (3,)
    accel_temp_coeff_m_s2_per_c: np.ndarray  # (3,)
    gm_sigma: np.ndarray  # (6,) stationary sigma of the GM states: gyro x,y,z, accel x,y,z
    gm_initial: np.ndarray  # (6,) GM state at the first (boot) sample
    vibration_phase_rad: np.ndarray  # (n_harmonics, 6) gyro x,y,z then accel x,y,z

    def as_dict(self) -> dict:
        g = self.gyro_bias_rad_s
        a = self.accel_bias_m_s2
        return {
            "gyro_bias_rad_s": g.tolist(),
            "gyro_bias_deg_h": (g / DEG_H_TO_RAD_S).tolist(),
            "accel_bias_m_s2": a.tolist(),
            "accel_bias_mg": (a / MG_TO_M_S2).tolist(),
            "gyro_matrix": self.gyro_matrix.tolist(),
            "accel_matrix": self.accel_matrix.tolist(),
            "gyro_temp_coeff_rad_s_per_c": self.gyro_temp_coeff_rad_s_per_c.tolist(),
            "accel_temp_coeff_m_s2_per_c": self.accel_temp_coeff_m_s2_per_c.tolist(),
            "gauss_markov_sigma_gyro_rad_s": self.gm_sigma[:3].tolist(),
            "gauss_markov_sigma_accel_m_s2": self.gm_sigma[3:].tolist(),
            "gauss_markov_initial_gyro_rad_s": self.gm_initial[:3].tolist(),
            "gauss_markov_initial_accel_m_s2": self.gm_initial[3:].tolist(),
            "vibration_phase_rad": self.vibration_phase_rad.tolist(),
        }


def _check_seed(seed: int) -> int:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    return int(seed)


def _rng(seed: int, tag: int) -> np.random.Generator:
    return np.random.default_rng([_check_seed(seed), tag])


def _error_matrix(z_scale: np.ndarray, z_mis: np.ndarray, scale: float, mis: float) -> np.ndarray:
    m = np.eye(3) + np.diag(z_scale * scale)
    off = ~np.eye(3, dtype=bool)
    m[off] += z_mis * mis
    return m


def draw_errors(imu: ImuGrade, seed: int, vibration: Vibration | None = None) -> DrawnErrors:
    """The turn-on error realisation of `seed` for grade `imu` (independent of duration and rate).

    Standard normals are drawn in a fixed order and then scaled, so one seed gives the same
    standardised errors for every grade.
    """
    rng = _rng(seed, _TAG_TURN_ON)
    z = rng.standard_normal(36)
    gyro_bias = z[0:3] * imu.gyro_bias_deg_h * DEG_H_TO_RAD_S
    accel_bias = z[3:6] * imu.accel_bias_mg * MG_TO_M_S2
    gyro_m = _error_matrix(z[6:9], z[9:15], imu.gyro_scale_ppm * PPM, imu.gyro_misalign_mrad * MRAD)
    accel_m = _error_matrix(z[15:18], z[18:24], imu.accel_scale_ppm * PPM, imu.accel_misalign_mrad * MRAD)
    gyro_tc = z[24:27] * imu.gyro_temp_coeff_deg_h_per_c * DEG_H_TO_RAD_S
    accel_tc = z[27:30] * imu.accel_temp_coeff_mg_per_c * MG_TO_M_S2
    gm_sigma = np.array(
        [gm_sigma_from_bias_instability(imu.gyro_bias_instability_deg_h * DEG_H_TO_RAD_S)] * 3
        + [gm_sigma_from_bias_instability(imu.accel_bias_instability_mg * MG_TO_M_S2)] * 3
    )
    gm_initial = z[30:36] * gm_sigma  # start in the stationary distribution
    n_harm = len(vibration.harmonics) if vibration is not None else 0
    phases = _rng(seed, _TAG_VIBRATION).uniform(0.0, 2.0 * np.pi, size=(8, 6))[:n_harm]
    return DrawnErrors(
        gyro_bias_rad_s=gyro_bias,
        accel_bias_m_s2=accel_bias,
        gyro_matrix=gyro_m,
        accel_matrix=accel_m,
        gyro_temp_coeff_rad_s_per_c=gyro_tc,
        accel_temp_coeff_m_s2_per_c=accel_tc,
        gm_sigma=gm_sigma,
        gm_initial=gm_initial,
        vibration_phase_rad=phases,
    )


def gauss_markov(innovations: np.ndarray, a: np.ndarray, x0: np.ndarray) -> np.ndarray:
    """First-order Gauss-Markov x_0 = x0, x_k = a x_{k-1} + w_k for each column of (N, K).

    innovations: (N, K) w_k (row 0 unused); a: (K,) in (0, 1]; x0: (K,). Returns (N, K).
    The recursion is solved in closed form per chunk of L samples,
        x_{c+j} = a^(j+1) x_{c-1} + a^j cumsum_i(a^-i w_{c+i}),
    vectorised over samples and axes; only the chunks loop in Python. L keeps a^-L below e^40
    (no overflow; after the a^j rescale the rounding error stays ~1e-16 of the state), so the
    loop runs N / L ~ N dt / (40 tau) times: once or twice for correlation times of minutes at
    100 Hz, at most N / 65536 times for slow processes, N times only if tau < dt / 40.
    """
    w = np.asarray(innovations, dtype=float)
    if w.ndim != 2:
        raise ValueError(f"innovations must be (N, K), got shape {w.shape}")
    return _gauss_markov_rows(np.ascontiguousarray(w.T), a, x0).T


def _gauss_markov_rows(w: np.ndarray, a: np.ndarray, x0: np.ndarray) -> np.ndarray:
    """gauss_markov on a (K, N) layout (one contiguous row per axis); returns (K, N)."""
    a = np.asarray(a, dtype=float)
    k, n = w.shape
    if a.shape != (k,) or np.any(a <= 0) or np.any(a > 1):
        raise ValueError(f"a must be {k} values in (0, 1], got {a}")
    out = np.empty((k, n))
    if n == 0:
        return out
    out[:, 0] = x0
    log_a = np.log(a)[:, None]  # <= 0
    worst = float(-log_a.min()) if k else 0.0
    chunk = _GM_MAX_CHUNK if worst == 0.0 else int(max(1, min(_GM_MAX_CHUNK, _GM_CHUNK_LOG / worst)))
    carry = np.asarray(x0, dtype=float).reshape(k, 1).copy()
    start = 1
    while start < n:
        stop = min(n, start + chunk)
        j = np.arange(stop - start, dtype=float)[None, :]
        shrink = np.exp(j * log_a)  # a^j
        acc = np.cumsum(w[:, start:stop] / shrink, axis=1)  # sum of a^-i w_i
        acc *= shrink
        acc += (shrink * a[:, None]) * carry  # a^(j+1) x_{c-1}
        out[:, start:stop] = acc
        carry = acc[:, -1:]
        start = stop
    return out


@dataclass
class SimResult:
    """Simulated IMU record from the log start on (see module docstring for every field)."""

    rate_hz: float
    seed: int
    scenario: Scenario
    imu: ImuGrade
    errors: DrawnErrors
    t_s: np.ndarray
    time_usec: np.ndarray
    omega_b_rad_s: np.ndarray
    f_b_m_s2: np.ndarray
    omega_true_b_rad_s: np.ndarray
    f_true_b_m_s2: np.ndarray
    omega_nb_b_rad_s: np.ndarray
    lat_rad: np.ndarray
    lon_rad: np.ndarray
    alt_m: np.ndarray
    v_ned_m_s: np.ndarray
    roll_rad: np.ndarray
    pitch_rad: np.ndarray
    yaw_rad: np.ndarray
    temperature_c: np.ndarray
    phases: tuple[Phase, ...]
    gyro_cal_offsets_rad_s: np.ndarray
    gyro_cal_window_s: tuple[float, float]
    log_start_index: int
    vibration: Vibration | None = None
    temperature: Temperature = field(default_factory=Temperature)
    truth: dict = field(default_factory=dict)

    def segment(self, phase: Phase) -> slice:
        """Row slice of this result's arrays covering `phase` (a logged phase)."""
        if not phase.logged:
            raise ValueError(f"phase {phase.kind} {phase.index} is before the log start")
        return slice(phase.start_index - self.log_start_index, phase.end_index - self.log_start_index)

    def stationary_phases(self) -> list[Phase]:
        return [p for p in self.phases if p.kind == STATIONARY]


def _vibration_rows(vib: Vibration, t_s: np.ndarray, phases: np.ndarray) -> np.ndarray:
    """(6, N) vibration: gyro x, y, z (rad/s) then accel x, y, z (m/s^2)."""
    amps = np.array(list(vib.gyro_amplitude_rad_s) + list(vib.accel_amplitude_m_s2))
    out = np.zeros((6, t_s.shape[0]))
    for h, rel in enumerate(vib.harmonics):
        if rel == 0:
            continue
        arg = (2.0 * np.pi * (h + 1) * vib.frequency_hz) * t_s[None, :] + phases[h][:, None]
        out += (rel * amps)[:, None] * np.sin(arg)
    return out


def simulate(
    scenario: Scenario,
    imu: ImuGrade,
    rate_hz: float,
    seed: int,
    *,
    vibration: Vibration | None = None,
    temperature: Temperature | None = None,
    gyro_cal_window_s: tuple[float, float] | None = None,
) -> SimResult:
    """Simulate `scenario` seen by an IMU of grade `imu` at `rate_hz`; deterministic in `seed`.

    gyro_cal_window_s: [start, end) seconds after boot over which ArduPilot's boot gyro
    calibration averages (it averages 0.5 s windows until two agree, about a second; see
    AP_InertialSensor::_init_gyro). Default (1, 2), or the second half of a boot rest shorter
    than 2 s. It must lie inside the boot rest; if it holds no sample (no boot rest) the offsets
    are NaN and messages with gyro_cal=True refuse to be built.
    """
    seed = _check_seed(seed)
    temperature = temperature or Temperature()
    traj = trajectory(scenario, rate_hz)
    rate_hz = traj.rate_hz
    n = traj.t_s.shape[0]
    if gyro_cal_window_s is None:
        boot = scenario.boot_s
        gyro_cal_window_s = (1.0, 2.0) if boot >= 2.0 else (0.5 * boot, boot)
    cal_a, cal_b = (float(x) for x in gyro_cal_window_s)
    if scenario.boot_s > 0 and not (0.0 <= cal_a < cal_b <= scenario.boot_s):
        raise ValueError(
            f"gyro calibration window {cal_a}..{cal_b} s must lie inside the boot rest "
            f"0..{scenario.boot_s} s (raise boot_s)"
        )
    errors = draw_errors(imu, seed, vibration)

    # Work on (3, N) rows (contiguous per axis); SimResult exposes (N, 3) views.
    omega_phys = traj.omega_ib_b_rad_s.T
    f_phys = traj.f_b_m_s2.T
    if vibration is not None:
        vib = _vibration_rows(vibration, traj.t_s, errors.vibration_phase_rad)
        omega_phys = omega_phys + vib[:3]
        f_phys = f_phys + vib[3:]
        del vib

    omega = errors.gyro_matrix @ omega_phys
    f = errors.accel_matrix @ f_phys
    omega += errors.gyro_bias_rad_s[:, None]
    f += errors.accel_bias_m_s2[:, None]

    temp_c = temperature.at(traj.t_s)
    if np.any(errors.gyro_temp_coeff_rad_s_per_c) or np.any(errors.accel_temp_coeff_m_s2_per_c):
        d_t = temp_c - temperature.reference_c
        omega += errors.gyro_temp_coeff_rad_s_per_c[:, None] * d_t
        f += errors.accel_temp_coeff_m_s2_per_c[:, None] * d_t

    # White noise: per-sample sigma = density * sqrt(rate) (IEEE Std 952 ARW / VRW). Drawn in
    # float32 (twice as fast; 1e-7 relative resolution of a noise term is far below anything).
    sigma_g = imu.gyro_arw_deg_rth * DEG_RTH_TO_RAD_S_RTHZ * math.sqrt(rate_hz)
    sigma_a = imu.accel_vrw_m_s_rth * M_S_RTH_TO_M_S2_RTHZ * math.sqrt(rate_hz)
    if sigma_g or sigma_a:
        white = _rng(seed, _TAG_WHITE).standard_normal((6, n), dtype=np.float32)
        omega += sigma_g * white[:3]
        f += sigma_a * white[3:]
        del white

    if np.any(errors.gm_sigma):
        dt = 1.0 / rate_hz
        tau = np.array([imu.gyro_bias_tau_s] * 3 + [imu.accel_bias_tau_s] * 3)
        a = np.exp(-dt / tau)
        q = errors.gm_sigma * np.sqrt(1.0 - a * a)  # keeps the process stationary
        innov = _rng(seed, _TAG_GM).standard_normal((6, n), dtype=np.float32) * q[:, None]
        gm = _gauss_markov_rows(innov, a, errors.gm_initial)
        del innov
        omega += gm[:3]
        f += gm[3:]
        del gm

    i_cal = slice(math.ceil(cal_a * rate_hz - 1e-9), math.ceil(cal_b * rate_hz - 1e-9))
    cal_rows = omega[:, i_cal]
    # ArduPilot averages float gyro readings while still: these become INS_GYROFFS_X/Y/Z.
    gyro_offsets = cal_rows.mean(axis=1) if cal_rows.shape[1] else np.full(3, np.nan)
    omega = omega.T
    f = f.T

    log_start = next((p.start_index for p in traj.phases if p.logged), n)
    keep = slice(log_start, n)
    t_log = traj.t_s[keep]
    time_usec = np.rint(np.arange(log_start, n) * (1e6 / rate_hz)).astype(np.int64)
    yaw = traj.yaw_rad[keep]
    result = SimResult(
        rate_hz=rate_hz,
        seed=seed,
        scenario=scenario,
        imu=imu,
        errors=errors,
        t_s=t_log,
        time_usec=time_usec,
        omega_b_rad_s=omega[keep],
        f_b_m_s2=f[keep],
        omega_true_b_rad_s=traj.omega_ib_b_rad_s[keep],
        f_true_b_m_s2=traj.f_b_m_s2[keep],
        omega_nb_b_rad_s=traj.omega_nb_b_rad_s[keep],
        lat_rad=traj.lat_rad[keep],
        lon_rad=traj.lon_rad[keep],
        alt_m=traj.alt_m[keep],
        v_ned_m_s=traj.v_ned_m_s[keep],
        roll_rad=np.full(yaw.shape, traj.roll_rad),
        pitch_rad=np.full(yaw.shape, traj.pitch_rad),
        yaw_rad=yaw,
        temperature_c=temp_c[keep],
        phases=traj.phases,
        gyro_cal_offsets_rad_s=gyro_offsets,
        gyro_cal_window_s=(cal_a, cal_b),
        log_start_index=log_start,
        vibration=vibration,
        temperature=temperature,
    )
    result.truth = _truth(result, traj)
    return result


def _truth(sim: SimResult, traj) -> dict:
    """JSON-ready record of everything the simulation decided (IMU clock only)."""
    scn = sim.scenario
    segments = []
    for p in sim.phases:
        if p.kind != STATIONARY:
            continue
        k = p.start_index
        segments.append(
            {
                "index": p.index,
                "t_start_s": p.t_start_s,
                "t_end_s": p.t_end_s,
                "samples": p.samples,
                "lat_deg": float(traj.lat_rad[k] / DEG),
                "lon_deg": float(traj.lon_rad[k] / DEG),
                "alt_m": float(traj.alt_m[k]),
                "roll_deg": scn.roll_deg,
                "pitch_deg": scn.pitch_deg,
                "heading_deg": float(p.heading_start_deg % 360.0),
                "gravity_m_s2": float(traj.gravity_m_s2[k]),
                "omega_true_b_rad_s": traj.omega_ib_b_rad_s[k].tolist(),
                "f_true_b_m_s2": traj.f_b_m_s2[k].tolist(),
            }
        )
    motion = {}
    for p in sim.phases:
        if p.kind in (BOOT, STATIONARY):
            continue
        a, b = p.start_index, p.end_index - 1
        motion.setdefault(p.kind, []).append(
            {
                "index": p.index,
                "start_lat_deg": float(traj.lat_rad[a] / DEG),
                "start_lon_deg": float(traj.lon_rad[a] / DEG),
                "end_lat_deg": float(traj.lat_rad[b] / DEG),
                "end_lon_deg": float(traj.lon_rad[b] / DEG),
                "heading_start_deg": p.heading_start_deg,
                "heading_end_deg": p.heading_end_deg,
            }
        )
    return {
        "generator": "sitl_replay.imu.simulate",
        "seed": sim.seed,
        "rate_hz": sim.rate_hz,
        "scenario": scn.as_dict(),
        "clock": {
            "imu_clock": "seconds since autopilot boot (time_usec / 1e6, time_boot_ms / 1e3)",
            "log_start_s": sim.t_s[0].item() if sim.t_s.size else None,
            "boot_rest_s": [0.0, scn.boot_s],
        },
        "phases": [p.as_dict() for p in sim.phases],
        "stationary_segments": segments,
        "motion": motion,
        "grade": sim.imu.as_dict(),
        "errors": sim.errors.as_dict(),
        "vibration": sim.vibration.as_dict() if sim.vibration else None,
        "temperature": sim.temperature.as_dict(),
        "gyro_cal": {
            "window_s": list(sim.gyro_cal_window_s),
            "offsets_rad_s": [None if math.isnan(x) else x for x in sim.gyro_cal_offsets_rad_s.tolist()],
        },
    }
