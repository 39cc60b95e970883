"""The error model's statistics match each grade's parameters (IEEE Std 952 definitions).

Overlapping Allan deviation at tau = 1 s against ARW / VRW, turn-on bias scatter over many seeds,
the Gauss-Markov generator against a plain recursion and against its Allan-deviation peak.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sitl_replay.grades import (
    ALLAN_FLOOR_PER_BIAS_INSTABILITY,
    GRADES,
    ImuGrade,
    gm_sigma_from_bias_instability,
    grade,
)
from sitl_replay.imu import MG_TO_M_S2, Vibration, draw_errors, gauss_markov, simulate
from sitl_replay.scenario import Scenario

DEG = math.pi / 180.0
REAL_GRADES = ["consumer", "industrial", "tactical", "navigation"]


def overlapping_adev(y: np.ndarray, rate_hz: float, tau_s: float) -> np.ndarray:
    """Overlapping Allan deviation of rate samples y (N, K) at tau (IEEE Std 952, eq. for sigma^2
    from phase x: sigma^2 = sum (x[i+2m] - 2 x[i+m] + x[i])^2 / (2 tau^2 (N - 2m)))."""
    m = round(tau_s * rate_hz)
    x = np.concatenate([np.zeros((1, y.shape[1])), np.cumsum(y, axis=0) / rate_hz])
    d = x[2 * m :] - 2 * x[m:-m] + x[: -2 * m]
    return np.sqrt(np.mean(d * d, axis=0) / (2 * (m / rate_hz) ** 2))


@pytest.mark.parametrize("name", REAL_GRADES)
def test_allan_deviation_at_one_second_is_arw_and_vrw(name):
    # bias instability off so that only white noise shapes sigma(1 s); 1000 s at 100 Hz gives
    # about 1500 degrees of freedom at tau = 1 s, i.e. ~2 % scatter of the estimate.
    imu = grade(name, gyro_bias_instability_deg_h=0.0, accel_bias_instability_mg=0.0)
    scn = Scenario(45.0, 0.0, 0.0, 30.0, 2.0, -3.0, stationary_s=1000.0, boot_s=2.0)
    sim = simulate(scn, imu, 100.0, 5 + REAL_GRADES.index(name))
    rows = sim.segment(sim.stationary_phases()[0])
    adev_g = overlapping_adev(sim.omega_b_rad_s[rows], 100.0, 1.0)
    adev_a = overlapping_adev(sim.f_b_m_s2[rows], 100.0, 1.0)
    arw = imu.gyro_arw_deg_rth * DEG / 60.0  # rad/s/sqrt(Hz): sigma(1 s) = N / sqrt(1 s)
    vrw = imu.accel_vrw_m_s_rth / 60.0
    np.testing.assert_allclose(adev_g, arw, rtol=0.10)
    np.testing.assert_allclose(adev_a, vrw, rtol=0.10)
    # and the -1/2 slope: sigma(4 s) = sigma(1 s) / 2
    np.testing.assert_allclose(overlapping_adev(sim.omega_b_rad_s[rows], 100.0, 4.0), arw / 2, rtol=0.12)


@pytest.mark.parametrize("name", REAL_GRADES)
def test_turn_on_bias_scatter_over_seeds_matches_the_preset(name):
    imu = GRADES[name]
    draws = [
        draw_errors(imu, seed)
        for seed in range(1000 * REAL_GRADES.index(name), 1000 * REAL_GRADES.index(name) + 600)
    ]
    gyro = np.array([d.gyro_bias_rad_s for d in draws]).ravel() / (DEG / 3600.0)
    accel = np.array([d.accel_bias_m_s2 for d in draws]).ravel() / MG_TO_M_S2
    assert np.std(gyro) == pytest.approx(imu.gyro_bias_deg_h, rel=0.10)
    assert np.std(accel) == pytest.approx(imu.accel_bias_mg, rel=0.10)
    assert abs(np.mean(gyro)) < 4 * imu.gyro_bias_deg_h / math.sqrt(gyro.size)
    # scale factor and misalignment: diagonal and off-diagonal scatter of M - I
    m = np.array([d.gyro_matrix - np.eye(3) for d in draws])
    diag = m[:, [0, 1, 2], [0, 1, 2]].ravel()
    off = m[:, ~np.eye(3, dtype=bool)].ravel()
    assert np.std(diag) == pytest.approx(imu.gyro_scale_ppm * 1e-6, rel=0.10)
    assert np.std(off) == pytest.approx(imu.gyro_misalign_mrad * 1e-3, rel=0.10)


def test_same_seed_same_errors_different_seed_different_bias():
    imu = GRADES["navigation"]
    a, b, c = draw_errors(imu, 3), draw_errors(imu, 3), draw_errors(imu, 4)
    np.testing.assert_array_equal(a.gyro_bias_rad_s, b.gyro_bias_rad_s)
    np.testing.assert_array_equal(a.accel_matrix, b.accel_matrix)
    assert np.all(a.gyro_bias_rad_s != c.gyro_bias_rad_s)
    assert np.all(a.accel_bias_m_s2 != c.accel_bias_m_s2)


def test_drawn_bias_does_not_depend_on_duration_or_rate():
    imu = GRADES["tactical"]
    s1 = simulate(Scenario(10.0, 0.0, 0.0, 0.0, stationary_s=5.0), imu, 50.0, 9)
    s2 = simulate(Scenario(10.0, 0.0, 0.0, 0.0, stationary_s=50.0, taxi_s=5.0), imu, 200.0, 9)
    np.testing.assert_array_equal(s1.errors.gyro_bias_rad_s, s2.errors.gyro_bias_rad_s)


def _plain_recursion(w, a, x0):
    x = np.empty_like(w)
    x[0] = x0
    for k in range(1, w.shape[0]):
        x[k] = a * x[k - 1] + w[k]
    return x


@settings(max_examples=40, deadline=None, derandomize=True)
@given(
    a=st.lists(st.floats(1e-3, 1.0), min_size=1, max_size=4),
    n=st.integers(1, 700),
    seed=st.integers(0, 1000),
)
def test_gauss_markov_chunks_equal_the_plain_recursion(a, n, seed):
    rng = np.random.default_rng(seed)
    a = np.array(a)
    w = rng.standard_normal((n, a.size))
    x0 = rng.standard_normal(a.size)
    np.testing.assert_allclose(gauss_markov(w, a, x0), _plain_recursion(w, a, x0), rtol=1e-9, atol=1e-9)


def test_gauss_markov_statistics_and_allan_peak():
    """Stationary sigma, lag-one correlation a, and Allan peak 0.664 B for the preset mapping."""
    tau_samples = 100.0
    a = math.exp(-1.0 / tau_samples)
    b_inst = 2.0  # bias instability, arbitrary units
    sigma = gm_sigma_from_bias_instability(b_inst)
    rng = np.random.default_rng(1)
    n = 1_000_000
    w = rng.standard_normal((n, 1)) * sigma * math.sqrt(1 - a * a)
    x = gauss_markov(w, np.array([a]), np.array([rng.standard_normal() * sigma]))[:, 0]
    assert np.std(x) == pytest.approx(sigma, rel=0.05)
    assert np.corrcoef(x[1:], x[:-1])[0, 1] == pytest.approx(a, abs=2e-3)
    taus = np.array([1.0, 1.5, 1.9, 2.3, 3.0]) * tau_samples
    adev = np.array([overlapping_adev(x[:, None], 1.0, t)[0] for t in taus])
    assert adev.max() == pytest.approx(ALLAN_FLOOR_PER_BIAS_INSTABILITY * b_inst, rel=0.05)
    assert np.argmax(adev) in (1, 2, 3)  # the peak sits near tau ~ 1.9 T


def test_bias_instability_shows_in_the_simulated_allan_floor():
    imu = grade("tactical", gyro_arw_deg_rth=0.0, gyro_bias_tau_s=20.0, gyro_bias_instability_deg_h=0.5)
    sim = simulate(Scenario(45.0, 0.0, 0.0, 0.0, stationary_s=8000.0), imu, 10.0, 2)
    rows = sim.segment(sim.stationary_phases()[0])
    adev = overlapping_adev(sim.omega_b_rad_s[rows], 10.0, 1.9 * 20.0) / (DEG / 3600.0)
    np.testing.assert_allclose(adev, 0.664 * 0.5, rtol=0.12)


def test_vibration_is_periodic_zero_mean_with_the_given_amplitude():
    vib = Vibration(
        frequency_hz=7.0,
        accel_amplitude_m_s2=(0.3, 0.0, 1.2),
        gyro_amplitude_rad_s=(0.01, 0.02, 0.0),
        harmonics=(1.0, 0.5),
    )
    scn = Scenario(45.0, 0.0, 0.0, 0.0, stationary_s=10.0)
    ideal = grade("ideal")
    base = simulate(scn, ideal, 200.0, 4)
    shaken = simulate(scn, ideal, 200.0, 4, vibration=vib)
    rows = shaken.segment(shaken.stationary_phases()[0])
    d_f = shaken.f_b_m_s2[rows] - base.f_b_m_s2[rows]
    d_w = shaken.omega_b_rad_s[rows] - base.omega_b_rad_s[rows]
    # 10 s holds a whole number of periods of 7 and 14 Hz: the mean vanishes
    np.testing.assert_allclose(d_f.mean(axis=0), 0.0, atol=1e-12)
    np.testing.assert_allclose(d_w.mean(axis=0), 0.0, atol=1e-14)
    # RMS of a + b/2 harmonics: A sqrt((1 + 0.25) / 2)
    rms = math.sqrt(1.25 / 2)
    np.testing.assert_allclose(np.sqrt(np.mean(d_f**2, axis=0)), np.array([0.3, 0.0, 1.2]) * rms, rtol=1e-6)
    np.testing.assert_allclose(np.sqrt(np.mean(d_w**2, axis=0)), np.array([0.01, 0.02, 0.0]) * rms, rtol=1e-6)
    # the spectrum peaks at the fundamental
    spec = np.abs(np.fft.rfft(d_f[:, 2]))
    freqs = np.fft.rfftfreq(d_f.shape[0], 1 / 200.0)
    assert freqs[np.argmax(spec)] == pytest.approx(7.0, abs=0.1)


def test_temperature_coefficient_moves_the_bias_with_the_warm_up():
    from sitl_replay.imu import Temperature

    imu = grade("ideal", gyro_temp_coeff_deg_h_per_c=0.01)
    temp = Temperature(start_c=20.0, final_c=40.0, tau_s=50.0, reference_c=40.0)
    sim = simulate(Scenario(45.0, 0.0, 0.0, 0.0, stationary_s=100.0), imu, 10.0, 8, temperature=temp)
    base = simulate(Scenario(45.0, 0.0, 0.0, 0.0, stationary_s=100.0), grade("ideal"), 10.0, 8)
    expected_t = 40.0 - 20.0 * np.exp(-sim.t_s / 50.0)
    np.testing.assert_allclose(sim.temperature_c, expected_t, rtol=1e-12)
    k = sim.errors.gyro_temp_coeff_rad_s_per_c
    assert np.all(k != 0)
    np.testing.assert_allclose(
        sim.omega_b_rad_s - base.omega_b_rad_s, (expected_t - 40.0)[:, None] * k, rtol=1e-9, atol=1e-20
    )


@pytest.mark.parametrize(
    "override", [{"gyro_bias_deg_h": -1.0}, {"gyro_bias_tau_s": 0.0}, {"accel_vrw_m_s_rth": float("nan")}]
)
def test_bad_grade_parameters_raise(override):
    with pytest.raises(ValueError, match="must be"):
        grade("navigation", **override)


def test_unknown_grade_and_parameter_raise():
    with pytest.raises(ValueError, match="unknown IMU grade"):
        grade("strategic")
    with pytest.raises(ValueError, match="unknown IMU parameter"):
        grade("navigation", gyro_bias=1.0)
    assert isinstance(grade("Navigation"), ImuGrade)
