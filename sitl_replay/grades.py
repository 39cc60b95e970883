"""IMU grade presets (consumer MEMS .. navigation) as 1-sigma error parameters, every one overridable.

Numbers follow the grade table of docs/physics.md (order of magnitude, datasheet classes named there).

API:
    ImuGrade                 frozen dataclass of error parameters in datasheet units
    GRADES                   name -> ImuGrade: consumer, industrial, tactical, navigation, ideal
    grade(name, **overrides) -> ImuGrade   preset with some parameters replaced (ValueError if bad)
    gm_sigma_from_bias_instability(b)      Gauss-Markov sigma whose Allan floor is 0.664 b

Units: deg/h for gyro biases, deg/sqrt(h) for angle random walk, mg for accelerometer biases,
m/s/sqrt(h) for velocity random walk, ppm for scale factor, mrad for misalignment, s for
correlation times, per degC for temperature coefficients. Conversions to SI live in imu.py.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np


def _p(help_text: str) -> dataclasses.Field:
    return field(metadata={"help": help_text})


@dataclass(frozen=True)
class ImuGrade:
    """1-sigma error parameters of one IMU class; sigmas are per axis, drawn independently."""

    name: str
    gyro_bias_deg_h: float = _p("1-sigma constant turn-on gyro bias per axis, deg/h")
    gyro_arw_deg_rth: float = _p("gyro angle random walk (white rate noise density), deg/sqrt(h)")
    gyro_bias_instability_deg_h: float = _p(
        "gyro bias instability B (Allan floor 0.664 B, IEEE Std 952), deg/h; 0 = off"
    )
    gyro_bias_tau_s: float = _p("correlation time of the gyro Gauss-Markov bias, s")
    gyro_scale_ppm: float = _p("1-sigma gyro scale-factor error per axis, ppm")
    gyro_misalign_mrad: float = _p("1-sigma gyro axis misalignment (each off-diagonal), mrad")
    gyro_temp_coeff_deg_h_per_c: float = _p(
        "1-sigma gyro bias temperature coefficient per axis, (deg/h)/degC"
    )
    accel_bias_mg: float = _p("1-sigma constant turn-on accelerometer bias per axis, mg")
    accel_vrw_m_s_rth: float = _p("accelerometer velocity random walk, m/s/sqrt(h)")
    accel_bias_instability_mg: float = _p("accelerometer bias instability B, mg; 0 = off")
    accel_bias_tau_s: float = _p("correlation time of the accelerometer Gauss-Markov bias, s")
    accel_scale_ppm: float = _p("1-sigma accelerometer scale-factor error per axis, ppm")
    accel_misalign_mrad: float = _p("1-sigma accelerometer axis misalignment, mrad")
    accel_temp_coeff_mg_per_c: float = _p(
        "1-sigma accelerometer bias temperature coefficient per axis, mg/degC"
    )

    def __post_init__(self) -> None:
        for f in parameter_fields():
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"{f.name} must be a number, got {value!r}")
            if not math.isfinite(value) or value < 0:
                raise ValueError(f"{f.name} must be finite and >= 0, got {value}")
        for tau_name in ("gyro_bias_tau_s", "accel_bias_tau_s"):
            if getattr(self, tau_name) <= 0:
                raise ValueError(f"{tau_name} must be > 0, got {getattr(self, tau_name)}")

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


def parameter_fields() -> list[dataclasses.Field]:
    """The numeric parameters of ImuGrade (everything except the name), in declaration order."""
    return [f for f in dataclasses.fields(ImuGrade) if f.name != "name"]


# Presets. Sources: docs/physics.md grade table; datasheet classes MPU-6000 / ICM-42688 (consumer),
# ADIS16470 (industrial: 8 deg/h in-run, 0.34 deg/sqrt(h), 0.037 m/s/sqrt(h), 13 ug in-run),
# Honeywell HG4930 (tactical: 0.25 deg/h, 0.04 deg/sqrt(h), 0.06 m/s/sqrt(h)) and HG9900
# (navigation: 0.003 deg/h, 0.002 deg/sqrt(h), 25 ug). Values the table does not give (scale
# factor, misalignment, correlation times, navigation-grade VRW of ~8 ug/sqrt(Hz)) are typical
# of the class, not a particular unit. The turn-on biases are deliberately NOT zero: with zero
# bias gyrocompassing looks far better than any real IMU allows.
GRADES: dict[str, ImuGrade] = {
    "consumer": ImuGrade(
        name="consumer",
        gyro_bias_deg_h=1800.0,  # 0.5 deg/s turn-on (table: 0.1-20 deg/s)
        gyro_arw_deg_rth=0.25,
        gyro_bias_instability_deg_h=10.0,
        gyro_bias_tau_s=100.0,
        gyro_scale_ppm=10000.0,
        gyro_misalign_mrad=10.0,
        gyro_temp_coeff_deg_h_per_c=0.0,
        accel_bias_mg=25.0,
        accel_vrw_m_s_rth=0.09,  # ~150 ug/sqrt(Hz)
        accel_bias_instability_mg=0.1,
        accel_bias_tau_s=100.0,
        accel_scale_ppm=10000.0,
        accel_misalign_mrad=10.0,
        accel_temp_coeff_mg_per_c=0.0,
    ),
    "industrial": ImuGrade(
        name="industrial",
        gyro_bias_deg_h=8.0,
        gyro_arw_deg_rth=0.34,
        gyro_bias_instability_deg_h=8.0,
        gyro_bias_tau_s=100.0,
        gyro_scale_ppm=1000.0,
        gyro_misalign_mrad=1.0,
        gyro_temp_coeff_deg_h_per_c=0.0,
        accel_bias_mg=0.013,
        accel_vrw_m_s_rth=0.037,
        accel_bias_instability_mg=0.013,
        accel_bias_tau_s=100.0,
        accel_scale_ppm=1000.0,
        accel_misalign_mrad=1.0,
        accel_temp_coeff_mg_per_c=0.0,
    ),
    "tactical": ImuGrade(
        name="tactical",
        gyro_bias_deg_h=0.25,
        gyro_arw_deg_rth=0.04,
        gyro_bias_instability_deg_h=0.1,
        gyro_bias_tau_s=300.0,
        gyro_scale_ppm=300.0,
        gyro_misalign_mrad=0.3,
        gyro_temp_coeff_deg_h_per_c=0.0,
        accel_bias_mg=0.5,
        accel_vrw_m_s_rth=0.06,
        accel_bias_instability_mg=0.025,
        accel_bias_tau_s=300.0,
        accel_scale_ppm=300.0,
        accel_misalign_mrad=0.3,
        accel_temp_coeff_mg_per_c=0.0,
    ),
    "navigation": ImuGrade(
        name="navigation",
        gyro_bias_deg_h=0.003,
        gyro_arw_deg_rth=0.002,
        gyro_bias_instability_deg_h=0.001,
        gyro_bias_tau_s=3600.0,
        gyro_scale_ppm=5.0,
        gyro_misalign_mrad=0.02,
        gyro_temp_coeff_deg_h_per_c=0.0,
        accel_bias_mg=0.025,
        accel_vrw_m_s_rth=0.005,
        accel_bias_instability_mg=0.005,
        accel_bias_tau_s=3600.0,
        accel_scale_ppm=100.0,
        accel_misalign_mrad=0.02,
        accel_temp_coeff_mg_per_c=0.0,
    ),
    # A perfect sensor: closed-form truth only (tests, kinematics checks).
    "ideal": ImuGrade(
        name="ideal",
        gyro_bias_deg_h=0.0,
        gyro_arw_deg_rth=0.0,
        gyro_bias_instability_deg_h=0.0,
        gyro_bias_tau_s=1.0,
        gyro_scale_ppm=0.0,
        gyro_misalign_mrad=0.0,
        gyro_temp_coeff_deg_h_per_c=0.0,
        accel_bias_mg=0.0,
        accel_vrw_m_s_rth=0.0,
        accel_bias_instability_mg=0.0,
        accel_bias_tau_s=1.0,
        accel_scale_ppm=0.0,
        accel_misalign_mrad=0.0,
        accel_temp_coeff_mg_per_c=0.0,
    ),
}


def grade(name: str, **overrides: float) -> ImuGrade:
    """The preset `name` with `overrides` (ImuGrade field names) replaced; ValueError if unknown."""
    key = name.strip().lower().replace("-", "_")
    key = {"consumer_mems": "consumer", "industrial_mems": "industrial"}.get(key, key)
    if key not in GRADES:
        raise ValueError(f"unknown IMU grade {name!r}; choose from {', '.join(GRADES)}")
    known = {f.name for f in parameter_fields()}
    unknown = sorted(set(overrides) - known)
    if unknown:
        raise ValueError(f"unknown IMU parameter(s) {', '.join(unknown)}")
    values = {k: float(v) for k, v in overrides.items() if v is not None}
    base = GRADES[key]
    if not values:
        return base
    return dataclasses.replace(base, name=f"{base.name}+custom", **values)


def _gm_allan_peak_ratio() -> float:
    """max over tau of sigma_Allan(tau) / sigma for a first-order Gauss-Markov process.

    Allan variance of GM with variance s^2, correlation time T (El-Sheimy et al., IEEE TIM 57(1)
    2008, eq. for the exponentially correlated process), x = tau / T:
        sigma_A^2 / s^2 = (2 / x) (1 - (3 - 4 exp(-x) + exp(-2 x)) / (2 x)).
    Peak ~0.4365 at x ~ 1.89.
    """
    x = np.linspace(0.05, 20.0, 40000)
    ratio2 = (2.0 / x) * (1.0 - (3.0 - 4.0 * np.exp(-x) + np.exp(-2.0 * x)) / (2.0 * x))
    return float(np.sqrt(ratio2.max()))


GM_ALLAN_PEAK_RATIO = _gm_allan_peak_ratio()
ALLAN_FLOOR_PER_BIAS_INSTABILITY = 0.664  # sigma_min = 0.664 B for flicker noise (IEEE Std 952)


def gm_sigma_from_bias_instability(bias_instability: float) -> float:
    """Stationary sigma of a Gauss-Markov bias whose Allan-deviation peak is 0.664 B (same units)."""
    return ALLAN_FLOOR_PER_BIAS_INSTABILITY * bias_instability / GM_ALLAN_PEAK_RATIO
