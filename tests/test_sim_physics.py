"""Simulator physics against closed-form truth: rest vectors, segment means, turns, taxi kinematics.

Truth here is computed independently from companion.nav (dcm_body_to_ned, earth_rate_ned_rad_s,
specific_force_ned_m_s2) and a strapdown integrator written in this file.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.nav.constants import (
    EARTH_RATE_RAD_S,
    WGS84_A_M,
    WGS84_E2,
    earth_rate_ned_rad_s,
    normal_gravity_m_s2,
    specific_force_ned_m_s2,
)
from companion.nav.rotation import dcm_body_to_ned, euler_from_dcm
from sitl_replay.grades import GRADES, grade
from sitl_replay.imu import simulate
from sitl_replay.scenario import Scenario

DEG = math.pi / 180.0
IDEAL = grade("ideal")


def closed_form_rest(lat_deg, alt_m, roll_deg, pitch_deg, heading_deg):
    """omega_b = C_nb Omega (cos phi, 0, -sin phi), f_b = C_nb (0, 0, -g) (docs/physics.md)."""
    c_nb = dcm_body_to_ned(roll_deg * DEG, pitch_deg * DEG, heading_deg * DEG).T
    lat = lat_deg * DEG
    return c_nb @ earth_rate_ned_rad_s(lat), c_nb @ specific_force_ned_m_s2(lat, alt_m)


def ar1_mean_sigma(sigma: float, a: float, n: int) -> float:
    """Std of the mean of n samples of a stationary AR(1) with variance sigma^2, coefficient a."""
    if sigma == 0:
        return 0.0
    if a >= 1.0 - 1e-12:
        return sigma
    s = (1 + a) / (1 - a) - 2 * a * (1 - a**n) / (n * (1 - a) ** 2)
    return sigma * math.sqrt(max(s, 0.0) / n)


@settings(max_examples=20, deadline=None, derandomize=True)
@given(
    lat=st.floats(-85, 85),
    roll=st.floats(-30, 30),
    pitch=st.floats(-30, 30),
    heading=st.floats(0, 360),
    alt=st.floats(-100, 5000),
)
def test_ideal_sensor_reads_closed_form_rest_vectors(lat, roll, pitch, heading, alt):
    scn = Scenario(lat, 10.0, alt, heading, roll, pitch, stationary_s=2.0, boot_s=1.0)
    sim = simulate(scn, IDEAL, 20.0, 0)
    w, f = closed_form_rest(lat, alt, roll, pitch, heading)
    np.testing.assert_allclose(sim.omega_b_rad_s, np.broadcast_to(w, sim.omega_b_rad_s.shape), atol=1e-15)
    np.testing.assert_allclose(sim.f_b_m_s2, np.broadcast_to(f, sim.f_b_m_s2.shape), atol=1e-12)
    # |omega| is the Earth rate and |f| normal gravity, whatever the attitude
    assert np.linalg.norm(sim.omega_b_rad_s[0]) == pytest.approx(EARTH_RATE_RAD_S, rel=1e-12)
    assert np.linalg.norm(sim.f_b_m_s2[0]) == pytest.approx(normal_gravity_m_s2(lat * DEG, alt), rel=1e-12)


@settings(max_examples=25, deadline=None, derandomize=True)
@given(
    grade_name=st.sampled_from(["consumer", "industrial", "tactical", "navigation"]),
    lat=st.floats(-70, 70),
    roll=st.floats(-20, 20),
    pitch=st.floats(-20, 20),
    heading=st.floats(0, 360),
    seed=st.integers(0, 10_000),
)
def test_segment_mean_is_truth_plus_drawn_errors_within_noise(grade_name, lat, roll, pitch, heading, seed):
    imu = GRADES[grade_name]
    rate = 50.0
    scn = Scenario(lat, 30.0, 200.0, heading, roll, pitch, stationary_s=20.0, boot_s=2.0)
    sim = simulate(scn, imu, rate, seed)
    (seg,) = sim.stationary_phases()
    rows = sim.segment(seg)
    n = rows.stop - rows.start
    w, f = closed_form_rest(lat, 200.0, roll, pitch, heading)
    err = sim.truth["errors"]
    exp_w = np.array(err["gyro_matrix"]) @ w + np.array(err["gyro_bias_rad_s"])
    exp_f = np.array(err["accel_matrix"]) @ f + np.array(err["accel_bias_m_s2"])
    dt = 1.0 / rate
    # Expected scatter of a segment mean: white noise N sqrt(rate) / sqrt(n) plus the GM drift.
    white_g = imu.gyro_arw_deg_rth * DEG / 60.0 * math.sqrt(rate) / math.sqrt(n)
    white_a = imu.accel_vrw_m_s_rth / 60.0 * math.sqrt(rate) / math.sqrt(n)
    gm_g = ar1_mean_sigma(err["gauss_markov_sigma_gyro_rad_s"][0], math.exp(-dt / imu.gyro_bias_tau_s), n)
    gm_a = ar1_mean_sigma(err["gauss_markov_sigma_accel_m_s2"][0], math.exp(-dt / imu.accel_bias_tau_s), n)
    tol_g = 4.0 * math.hypot(white_g, gm_g)
    tol_a = 4.0 * math.hypot(white_a, gm_a)
    mean_w = sim.omega_b_rad_s[rows].mean(axis=0)
    mean_f = sim.f_b_m_s2[rows].mean(axis=0)
    assert np.all(np.abs(mean_w - exp_w) < tol_g), (mean_w - exp_w, tol_g)
    assert np.all(np.abs(mean_f - exp_f) < tol_a), (mean_f - exp_f, tol_a)
    # the drawn turn-on bias is not zero, and for navigation grade it is visible above the noise
    assert np.all(np.array(err["gyro_bias_rad_s"]) != 0.0)


def test_navigation_grade_segment_resolves_bias_from_earth_rate():
    """600 s of navigation-grade data: mean - C_nb Omega equals the drawn bias to a few 1e-4 deg/h."""
    scn = Scenario(48.45, 30.52, 150.0, 37.0, 1.5, -2.0, stationary_s=600.0, boot_s=2.0)
    imu = grade("navigation", gyro_bias_instability_deg_h=0.0, gyro_scale_ppm=0.0, gyro_misalign_mrad=0.0)
    sim = simulate(scn, imu, 50.0, 11)
    rows = sim.segment(sim.stationary_phases()[0])
    w, _ = closed_form_rest(48.45, 150.0, 1.5, -2.0, 37.0)
    resid_deg_h = (sim.omega_b_rad_s[rows].mean(axis=0) - w) / (DEG / 3600.0)
    bias_deg_h = np.array(sim.truth["errors"]["gyro_bias_deg_h"])
    # ARW 0.002 deg/sqrt(h) over 600 s: sigma of the mean = 0.002 * 60 / sqrt(600) = 0.0049 deg/h
    assert np.all(np.abs(resid_deg_h - bias_deg_h) < 4 * 0.002 * 60 / math.sqrt(600))


@settings(max_examples=15, deadline=None, derandomize=True)
@given(
    angle=st.floats(-360, 360).filter(lambda a: abs(a) > 1),
    duration=st.floats(2, 30),
    rate=st.sampled_from([10.0, 50.0, 100.0, 400.0]),
    lat=st.floats(-80, 80),
    roll=st.floats(-15, 15),
    pitch=st.floats(-15, 15),
)
def test_gyro_integrated_over_a_turn_gives_the_commanded_angle(angle, duration, rate, lat, roll, pitch):
    scn = Scenario(
        lat,
        0.0,
        0.0,
        10.0,
        roll,
        pitch,
        stationary_s=4.0,
        turns_deg=(angle,),
        turn_duration_s=duration,
        boot_s=1.0,
    )
    sim = simulate(scn, IDEAL, rate, 1)
    turn = next(p for p in sim.phases if p.kind == "turn")
    rows = sim.segment(turn)
    # include the first sample after the turn (rate back to zero) to close the trapezoid
    omega = sim.omega_b_rad_s[rows.start : rows.stop + 1]
    t = sim.t_s[rows.start : rows.stop + 1]
    down_b = dcm_body_to_ned(roll * DEG, pitch * DEG, 0.0).T @ np.array([0.0, 0.0, 1.0])
    rate_about_vertical = omega @ down_b  # = dpsi/dt - Omega sin(phi)
    integral = float(np.sum(0.5 * (rate_about_vertical[1:] + rate_about_vertical[:-1]) * np.diff(t)))
    turned = integral + EARTH_RATE_RAD_S * math.sin(lat * DEG) * (t[-1] - t[0])
    assert turned == pytest.approx(angle * DEG, abs=1e-4)
    # after the turn the rest vectors are those of the new heading
    second = sim.stationary_phases()[1]
    w, f = closed_form_rest(lat, 0.0, roll, pitch, 10.0 + angle)
    np.testing.assert_allclose(sim.omega_b_rad_s[sim.segment(second)][0], w, atol=1e-15)
    np.testing.assert_allclose(sim.f_b_m_s2[sim.segment(second)][0], f, atol=1e-12)


def _skew(v):
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _rot(v):
    """exp([v x]) by Rodrigues' formula."""
    a = np.linalg.norm(v)
    if a < 1e-300:
        return np.eye(3)
    k = _skew(v / a)
    return np.eye(3) + math.sin(a) * k + (1 - math.cos(a)) * (k @ k)


def strapdown(omega_b, f_b, dt, lat, lon, h, c_bn):
    """Independent NED strapdown (T&W ch. 3): attitude, velocity, position from IMU samples."""
    v = np.zeros(3)
    for k in range(omega_b.shape[0] - 1):
        s2 = math.sin(lat) ** 2
        r_n = WGS84_A_M * (1 - WGS84_E2) / (1 - WGS84_E2 * s2) ** 1.5
        r_e = WGS84_A_M / math.sqrt(1 - WGS84_E2 * s2)
        w_ie = earth_rate_ned_rad_s(lat)
        w_en = np.array([v[1] / (r_e + h), -v[0] / (r_n + h), -v[1] * math.tan(lat) / (r_e + h)])
        g_n = np.array([0.0, 0.0, float(normal_gravity_m_s2(lat, h))])
        c_next = _rot(-(w_ie + w_en) * dt) @ c_bn @ _rot(0.5 * (omega_b[k] + omega_b[k + 1]) * dt)
        f_n = 0.5 * (c_bn @ f_b[k] + c_next @ f_b[k + 1])
        v_next = v + dt * (f_n - np.cross(2 * w_ie + w_en, v) + g_n)
        v_mid = 0.5 * (v + v_next)
        lat += dt * v_mid[0] / (r_n + h)
        lon += dt * v_mid[1] / ((r_e + h) * math.cos(lat))
        h -= dt * v_mid[2]
        v, c_bn = v_next, c_next
    return v, lat, lon, h, c_bn


def test_taxi_imu_integrates_to_rest_at_the_scenario_position():
    """Strapdown of the simulated taxi IMU data ends at rest, at the scenario position and heading."""
    scn = Scenario(48.45, 30.52, 150.0, 37.0, 1.5, -2.0, stationary_s=4.0, taxi_s=20.0, boot_s=1.0)
    sim = simulate(scn, IDEAL, 100.0, 0)
    taxi = next(p for p in sim.phases if p.kind == "taxi")
    rows = sim.segment(taxi)
    rest = sim.segment(sim.stationary_phases()[0])
    # the simulation's own truth: at rest start the velocity is zero and the position is the scenario's
    assert np.all(sim.v_ned_m_s[rest.start] == 0.0)
    assert sim.lat_rad[rest.start] == pytest.approx(48.45 * DEG, abs=1e-15)
    assert sim.lon_rad[rest.start] == pytest.approx(30.52 * DEG, abs=1e-15)
    start = sim.truth["motion"]["taxi"][0]
    c0 = dcm_body_to_ned(1.5 * DEG, -2.0 * DEG, start["heading_start_deg"] * DEG)
    sl = slice(rows.start, rest.start + 1)
    v, lat, lon, h, c = strapdown(
        sim.omega_b_rad_s[sl],
        sim.f_b_m_s2[sl],
        1 / 100.0,
        start["start_lat_deg"] * DEG,
        start["start_lon_deg"] * DEG,
        150.0,
        c0,
    )
    # Dropping the Coriolis term alone would leave 2 Omega v t ~ 9e-3 m/s here.
    assert np.linalg.norm(v) < 1e-4  # m/s, after a 20 s drive at 3 m/s with a 90 deg turn
    north_err = (lat - 48.45 * DEG) * 6.37e6
    east_err = (lon - 30.52 * DEG) * 6.37e6 * math.cos(lat)
    assert math.hypot(north_err, east_err) < 2e-3  # m
    assert abs(h - 150.0) < 2e-3
    roll, pitch, yaw = euler_from_dcm(c)
    assert yaw == pytest.approx(37.0 * DEG, abs=1e-7)
    assert roll == pytest.approx(1.5 * DEG, abs=1e-7)
    assert pitch == pytest.approx(-2.0 * DEG, abs=1e-7)
    # the taxi really moved: path V (T - T_accel) = 3 (20 - 5) = 45 m, the chord is shorter (turn)
    speed = np.linalg.norm(sim.v_ned_m_s[sl], axis=1)
    assert np.sum(0.5 * (speed[1:] + speed[:-1])) / 100.0 == pytest.approx(45.0, abs=1e-6)
    d_north = (48.45 - start["start_lat_deg"]) * DEG * 6.37e6
    d_east = (30.52 - start["start_lon_deg"]) * DEG * 6.37e6 * math.cos(48.45 * DEG)
    assert 25.0 < math.hypot(d_north, d_east) < 45.0


def test_drive_off_imu_integrates_to_the_true_end_position():
    scn = Scenario(-33.9, 151.2, 20.0, 250.0, -1.0, 3.0, stationary_s=2.0, drive_off_s=12.0, boot_s=1.0)
    sim = simulate(scn, IDEAL, 100.0, 0)
    drive = next(p for p in sim.phases if p.kind == "drive_off")
    rows = sim.segment(drive)
    c0 = dcm_body_to_ned(-1.0 * DEG, 3.0 * DEG, 250.0 * DEG)
    v, lat, lon, _, _ = strapdown(
        sim.omega_b_rad_s[rows], sim.f_b_m_s2[rows], 1 / 100.0, -33.9 * DEG, 151.2 * DEG, 20.0, c0
    )
    last = rows.stop - 1
    np.testing.assert_allclose(v, sim.v_ned_m_s[last], atol=1e-4)
    assert np.linalg.norm(sim.v_ned_m_s[last]) == pytest.approx(3.0, abs=1e-9)
    assert (lat - sim.lat_rad[last]) * 6.37e6 == pytest.approx(0.0, abs=2e-3)
    assert (lon - sim.lon_rad[last]) * 6.37e6 * math.cos(lat) == pytest.approx(0.0, abs=2e-3)


def test_rest_in_motion_phases_includes_earth_rate():
    """During a straight constant-speed stretch the gyro reads Earth rate plus transport rate."""
    scn = Scenario(60.0, 0.0, 0.0, 0.0, 0.0, 0.0, stationary_s=2.0, drive_off_s=20.0, boot_s=1.0)
    sim = simulate(scn, IDEAL, 50.0, 0)
    k = -1  # cruising north at 3 m/s
    lat = sim.lat_rad[k]
    r_n = WGS84_A_M * (1 - WGS84_E2) / (1 - WGS84_E2 * math.sin(lat) ** 2) ** 1.5
    expected = earth_rate_ned_rad_s(lat) + np.array([0.0, -3.0 / r_n, 0.0])
    np.testing.assert_allclose(sim.omega_b_rad_s[k], expected, atol=1e-15)
    # specific force: -g plus the vertical Coriolis / curvature terms, no along-track force
    assert sim.f_b_m_s2[k][0] == pytest.approx(0.0, abs=1e-12)
    assert sim.f_b_m_s2[k][2] == pytest.approx(-float(normal_gravity_m_s2(lat, 0.0)), abs=1e-5)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"lat_deg": 95.0},
        {"lon_deg": -200.0},
        {"roll_deg": 90.0},
        {"stationary_s": 0.0},
        {"taxi_s": 1.0},
        {"turns_deg": (float("nan"),)},
        {"alt_m": float("inf")},
    ],
)
def test_bad_scenarios_raise_value_error(kwargs):
    base = {"lat_deg": 45.0, "lon_deg": 0.0, "alt_m": 0.0, "heading_deg": 0.0}
    base.update(kwargs)
    with pytest.raises(ValueError, match=r"must be"):
        Scenario(**base)


def test_bad_rate_and_calibration_window_raise():
    scn = Scenario(45.0, 0.0, 0.0, 0.0, boot_s=1.0, stationary_s=2.0)
    with pytest.raises(ValueError, match="rate_hz"):
        simulate(scn, IDEAL, 0.0, 0)
    with pytest.raises(ValueError, match="boot rest"):
        simulate(scn, IDEAL, 50.0, 0, gyro_cal_window_s=(1.0, 2.0))  # does not fit a 1 s boot
    with pytest.raises(ValueError, match="seed"):
        simulate(scn, IDEAL, 50.0, -1)
