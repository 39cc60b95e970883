"""Vehicle scenarios (boot rest, taxi, stationary periods, yaw turns, drive-off) and their exact kinematics.

Produces the true specific force and angular rate an ideal FRD IMU senses, Earth rate included.

API:
    Scenario(lat_deg, lon_deg, alt_m, heading_deg, roll_deg=0, pitch_deg=0, stationary_s=300,
             turns_deg=(), turn_duration_s=10, taxi_s=0, taxi_speed_m_s=3, taxi_turn_deg=90,
             drive_off_s=0, drive_off_speed_m_s=3, boot_s=10)
        heading_deg is the true heading during the FIRST stationary period, the "scenario
        position" is where the vehicle stands then; stationary_s is the total stationary time,
        split equally between len(turns_deg) + 1 periods.
    Phase       one row of the phase table (kind, sample index range, IMU-clock times)
    trajectory(scenario, rate_hz) -> Trajectory   per-sample truth on the IMU clock (s since boot)

Kinematics: the local-geographic (NED) mechanisation run backwards (Titterton & Weston,
Strapdown Inertial Navigation Technology, 2nd ed., sec. 3.5.3, local geographic frame):
    omega_ib^b = C_n^b (omega_ie^n + omega_en^n) + omega_nb^b
    f^n        = dv^n/dt + (2 omega_ie^n + omega_en^n) x v^n - g^n      (velocity equation for f)
    omega_ie^n = Omega (cos phi, 0, -sin phi)                           (docs/physics.md)
    omega_en^n = (v_E / (R_E + h), -v_N / (R_N + h), -v_E tan phi / (R_E + h))   (transport rate)
g is WGS84 normal gravity (gravitation plus centrifugal), so at rest f^n = (0, 0, -g).
Roll and pitch (ZYX Euler) stay constant; the body turns about the local vertical only, so
omega_nb^n = (0, 0, dpsi/dt) and C_n^b = (R_z(psi) C_b^n(roll, pitch, 0))^T. The vehicle moves
horizontally along its heading at constant height. Speed and heading profiles are raised-cosine
steps S(u) = u - sin(2 pi u) / (2 pi): rate and acceleration are zero at both ends, so every
phase starts and ends at rest or at constant speed with no jumps in rate.
Positions come from the velocity by the trapezoidal rule on the sample grid and are shifted so
that the first stationary sample sits exactly at the scenario's latitude/longitude.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from companion.nav.constants import (
    EARTH_RATE_RAD_S,
    WGS84_A_M,
    WGS84_E2,
    normal_gravity_m_s2,
)
from companion.nav.rotation import dcm_body_to_ned

DEG = math.pi / 180.0
MIN_RATE_HZ = 1.0
MAX_RATE_HZ = 2000.0

STATIONARY = "stationary"
BOOT = "boot"
TAXI = "taxi"
TURN = "turn"
DRIVE_OFF = "drive_off"


def _check(name: str, value: float, lo: float, hi: float, *, lo_open: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{name} must be a number, got {value!r}")
    value = float(value)
    ok = math.isfinite(value) and (value > lo if lo_open else value >= lo) and value <= hi
    if not ok:
        bracket = "(" if lo_open else "["
        raise ValueError(f"{name} must be in {bracket}{lo:g}, {hi:g}], got {value}")
    return value


@dataclass(frozen=True)
class Scenario:
    """Where the vehicle stands, how it is tilted, and the timeline of what it does (SI, degrees)."""

    lat_deg: float
    lon_deg: float
    alt_m: float
    heading_deg: float
    roll_deg: float = 0.0
    pitch_deg: float = 0.0
    stationary_s: float = 300.0
    turns_deg: tuple[float, ...] = ()
    turn_duration_s: float = 10.0
    taxi_s: float = 0.0
    taxi_speed_m_s: float = 3.0
    taxi_turn_deg: float = 90.0
    drive_off_s: float = 0.0
    drive_off_speed_m_s: float = 3.0
    boot_s: float = 10.0

    def __post_init__(self) -> None:
        _check("lat_deg", self.lat_deg, -89.9, 89.9)
        _check("lon_deg", self.lon_deg, -180.0, 180.0)
        _check("alt_m", self.alt_m, -500.0, 20000.0)
        _check("heading_deg", self.heading_deg, -360.0, 720.0)
        _check("roll_deg", self.roll_deg, -80.0, 80.0)
        _check("pitch_deg", self.pitch_deg, -80.0, 80.0)
        _check("stationary_s", self.stationary_s, 0.0, 1e7, lo_open=True)
        turns = tuple(float(_check("turn angle (deg)", a, -3600.0, 3600.0)) for a in self.turns_deg)
        object.__setattr__(self, "turns_deg", turns)
        if turns:
            _check("turn_duration_s", self.turn_duration_s, 0.0, 3600.0, lo_open=True)
        if self.taxi_s != 0:
            _check("taxi_s", self.taxi_s, 2.0, 3600.0)
            _check("taxi_speed_m_s", self.taxi_speed_m_s, 0.0, 50.0)
            _check("taxi_turn_deg", self.taxi_turn_deg, -360.0, 360.0)
        if self.drive_off_s != 0:
            _check("drive_off_s", self.drive_off_s, 1.0, 3600.0)
            _check("drive_off_speed_m_s", self.drive_off_speed_m_s, 0.0, 50.0)
        _check("boot_s", self.boot_s, 0.0, 3600.0)

    @property
    def n_stationary(self) -> int:
        return len(self.turns_deg) + 1

    def as_dict(self) -> dict:
        d = asdict(self)
        d["turns_deg"] = list(self.turns_deg)
        return d


@dataclass(frozen=True)
class Phase:
    """One phase on the IMU clock: samples [start_index, end_index) of the global sample grid.

    t_start_s / t_end_s are seconds since the autopilot's boot (the IMU message clock);
    t_end_s is the time of the first sample AFTER the phase. logged=False for the boot rest
    that happens before the log starts.
    """

    kind: str
    index: int  # running number within its kind (stationary 0, 1, ...)
    start_index: int
    end_index: int
    t_start_s: float
    t_end_s: float
    heading_start_deg: float
    heading_end_deg: float
    logged: bool = True

    @property
    def samples(self) -> int:
        return self.end_index - self.start_index

    def as_dict(self) -> dict:
        d = asdict(self)
        d["samples"] = self.samples
        return d


@dataclass
class Trajectory:
    """Per-sample truth on the global sample grid (boot rest included), SI units."""

    rate_hz: float
    t_s: np.ndarray  # (N,) s since boot
    lat_rad: np.ndarray  # (N,)
    lon_rad: np.ndarray  # (N,)
    alt_m: np.ndarray  # (N,)
    v_ned_m_s: np.ndarray  # (N, 3)
    roll_rad: float
    pitch_rad: float
    yaw_rad: np.ndarray  # (N,) unwrapped true heading
    yaw_rate_rad_s: np.ndarray  # (N,)
    omega_ib_b_rad_s: np.ndarray  # (N, 3) what an ideal gyro reads
    f_b_m_s2: np.ndarray  # (N, 3) what an ideal accelerometer reads
    omega_nb_b_rad_s: np.ndarray  # (N, 3) body rate relative to the local level frame
    gravity_m_s2: np.ndarray  # (N,)
    phases: tuple[Phase, ...] = field(default_factory=tuple)


def _smooth_step(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Raised-cosine step S(u) = u - sin(2 pi u) / (2 pi) and its derivative, u in [0, 1]."""
    two_pi_u = 2.0 * np.pi * u
    return u - np.sin(two_pi_u) / (2.0 * np.pi), 1.0 - np.cos(two_pi_u)


def radii_m(lat_rad: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Meridian R_N = a (1 - e^2) / W^3 and prime-vertical R_E = a / W, W = sqrt(1 - e^2 sin^2 phi)."""
    s2 = np.sin(lat_rad) ** 2
    w = np.sqrt(1.0 - WGS84_E2 * s2)
    return WGS84_A_M * (1.0 - WGS84_E2) / w**3, WGS84_A_M / w


def _phase_counts(scn: Scenario, rate_hz: float) -> list[tuple[str, int, float, float]]:
    """(kind, samples, heading_start_deg, heading_end_deg) of each phase in time order."""

    def n_of(seconds: float) -> int:
        # Durations snap to whole samples so every phase boundary falls on a sample.
        return max(1, round(seconds * rate_hz))

    heading0 = float(scn.heading_deg)
    rows: list[tuple[str, int, float, float]] = []
    start_heading = heading0 - (scn.taxi_turn_deg if scn.taxi_s > 0 else 0.0)
    if scn.boot_s > 0:
        rows.append((BOOT, round(scn.boot_s * rate_hz), start_heading, start_heading))
    if scn.taxi_s > 0:
        rows.append((TAXI, n_of(scn.taxi_s), start_heading, heading0))
    seg_s = scn.stationary_s / scn.n_stationary
    heading = heading0
    for i in range(scn.n_stationary):
        rows.append((STATIONARY, n_of(seg_s), heading, heading))
        if i < len(scn.turns_deg):
            rows.append((TURN, n_of(scn.turn_duration_s), heading, heading + scn.turns_deg[i]))
            heading += scn.turns_deg[i]
    if scn.drive_off_s > 0:
        rows.append((DRIVE_OFF, n_of(scn.drive_off_s), heading, heading))
    return [r for r in rows if r[1] > 0]


def _profiles(kind: str, n: int, rate_hz: float, scn: Scenario, h0: float, h1: float):
    """Speed (m/s), its derivative, yaw (rad) and yaw rate (rad/s) over one phase's n samples."""
    duration = n / rate_hz
    u = np.arange(n) / n  # local time in [0, 1): the next phase's first sample is u = 1
    speed = np.zeros(n)
    accel = np.zeros(n)
    yaw = np.full(n, h0 * DEG)
    yaw_rate = np.zeros(n)
    if kind == TURN:
        s, ds = _smooth_step(u)
        yaw = (h0 + (h1 - h0) * s) * DEG
        yaw_rate = (h1 - h0) * DEG * ds / duration
    elif kind == TAXI:
        # accelerate over the first quarter, brake over the last quarter, turn in the middle
        v = scn.taxi_speed_m_s
        frac_a = 0.25
        ua = u / frac_a
        ud = (u - (1.0 - frac_a)) / frac_a
        sa, dsa = _smooth_step(np.clip(ua, 0.0, 1.0))
        sd, dsd = _smooth_step(np.clip(ud, 0.0, 1.0))
        t_a = frac_a * duration
        speed = v * np.where(u < frac_a, sa, np.where(u >= 1.0 - frac_a, 1.0 - sd, 1.0))
        accel = np.where(u < frac_a, v * dsa / t_a, np.where(u >= 1.0 - frac_a, -v * dsd / t_a, 0.0))
        turn_a, turn_b = 0.35, 0.65
        ut = np.clip((u - turn_a) / (turn_b - turn_a), 0.0, 1.0)
        st, dst = _smooth_step(ut)
        yaw = (h0 + (h1 - h0) * st) * DEG
        in_turn = (u >= turn_a) & (u < turn_b)
        yaw_rate = np.where(in_turn, (h1 - h0) * DEG * dst / ((turn_b - turn_a) * duration), 0.0)
    elif kind == DRIVE_OFF:
        v = scn.drive_off_speed_m_s
        t_a = min(0.5 * duration, 5.0)
        t = u * duration
        sa, dsa = _smooth_step(np.clip(t / t_a, 0.0, 1.0))
        speed = v * sa
        accel = np.where(t < t_a, v * dsa / t_a, 0.0)
    return speed, accel, yaw, yaw_rate


def phase_table(scn: Scenario, rate_hz: float) -> tuple[Phase, ...]:
    """The phases of `scn` sampled at `rate_hz`, with sample ranges and IMU-clock times."""
    rate_hz = _check("rate_hz", rate_hz, MIN_RATE_HZ, MAX_RATE_HZ)
    phases = []
    start = 0
    counters: dict[str, int] = {}
    for kind, n, h0, h1 in _phase_counts(scn, rate_hz):
        idx = counters.get(kind, 0)
        counters[kind] = idx + 1
        phases.append(
            Phase(
                kind=kind,
                index=idx,
                start_index=start,
                end_index=start + n,
                t_start_s=start / rate_hz,
                t_end_s=(start + n) / rate_hz,
                heading_start_deg=h0,
                heading_end_deg=h1,
                logged=kind != BOOT,
            )
        )
        start += n
    return tuple(phases)


def _cumtrapz(y: np.ndarray, dt: float) -> np.ndarray:
    """Cumulative trapezoidal integral of a 1-D array, starting at 0."""
    out = np.zeros_like(y)
    np.cumsum(0.5 * dt * (y[1:] + y[:-1]), out=out[1:])
    return out


def _cross_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b for (3, N) arrays of column vectors."""
    return np.stack((a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]))


def trajectory(scn: Scenario, rate_hz: float) -> Trajectory:
    """True kinematics and ideal IMU readings of `scn` at every sample (see module docstring)."""
    phases = phase_table(scn, rate_hz)
    dt = 1.0 / rate_hz
    parts = [
        _profiles(p.kind, p.samples, rate_hz, scn, p.heading_start_deg, p.heading_end_deg) for p in phases
    ]
    speed = np.concatenate([p[0] for p in parts])
    accel = np.concatenate([p[1] for p in parts])
    yaw = np.concatenate([p[2] for p in parts])
    yaw_rate = np.concatenate([p[3] for p in parts])
    n = speed.shape[0]
    t_s = np.arange(n) / rate_hz

    # Vectors are (3, N) internally (one contiguous row per axis: fast small matmuls); the
    # Trajectory exposes (N, 3) views of them.
    cy, sy = np.cos(yaw), np.sin(yaw)
    zero = np.zeros(n)
    v_ned = np.stack((speed * cy, speed * sy, zero))
    a_ned = np.stack((accel * cy - speed * yaw_rate * sy, accel * sy + speed * yaw_rate * cy, zero))

    # Positions: integrate and pin the first stationary sample to the scenario's position.
    lat0 = scn.lat_deg * DEG
    lon0 = scn.lon_deg * DEG
    h = float(scn.alt_m)
    rest = next(p.start_index for p in phases if p.kind == STATIONARY)
    r_n0, _ = radii_m(lat0)
    north_m = _cumtrapz(v_ned[0], dt)
    lat = lat0 + (north_m - north_m[rest]) / (r_n0 + h)
    r_n, r_e = radii_m(lat)
    lon_int = _cumtrapz(v_ned[1] / ((r_e + h) * np.cos(lat)), dt)
    lon = lon0 + (lon_int - lon_int[rest])
    alt = np.full(n, h)

    w_ie = np.stack((EARTH_RATE_RAD_S * np.cos(lat), zero, -EARTH_RATE_RAD_S * np.sin(lat)))
    w_en = np.stack((v_ned[1] / (r_e + h), -v_ned[0] / (r_n + h), -v_ned[1] * np.tan(lat) / (r_e + h)))
    g = np.asarray(normal_gravity_m_s2(lat, alt), dtype=float)

    f_ned = a_ned + _cross_rows(2.0 * w_ie + w_en, v_ned)
    f_ned[2] -= g
    w_nb_n = np.stack((zero, zero, yaw_rate))
    w_ib_n = w_ie + w_en + w_nb_n

    roll = scn.roll_deg * DEG
    pitch = scn.pitch_deg * DEG
    m_t = dcm_body_to_ned(roll, pitch, 0.0).T  # C_b^n(psi) = R_z(psi) C_b^n(roll, pitch, 0)

    def to_body(x_n: np.ndarray) -> np.ndarray:
        # x^b = C_n^b x^n = M^T R_z(psi)^T x^n; returned as an (N, 3) view of a (3, N) array
        level = np.stack((cy * x_n[0] + sy * x_n[1], -sy * x_n[0] + cy * x_n[1], x_n[2]))
        return (m_t @ level).T

    return Trajectory(
        rate_hz=rate_hz,
        t_s=t_s,
        lat_rad=lat,
        lon_rad=lon,
        alt_m=alt,
        v_ned_m_s=v_ned.T,
        roll_rad=roll,
        pitch_rad=pitch,
        yaw_rad=yaw,
        yaw_rate_rad_s=yaw_rate,
        omega_ib_b_rad_s=to_body(w_ib_n),
        f_b_m_s2=to_body(f_ned),
        omega_nb_b_rad_s=to_body(w_nb_n),
        gravity_m_s2=g,
        phases=phases,
    )
