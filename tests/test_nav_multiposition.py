"""Multi-position alignment against closed forms: two exact rests 180 deg apart give back the
horizontal gyro bias and the true heading; the vertical bias stays in the latitude, as the model
says; the posterior sigmas match a Monte Carlo of noisy rests."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.nav.alignment import gyrocompass
from companion.nav.constants import DEG_PER_H_TO_RAD_S, EARTH_RATE_RAD_S, earth_rate_ned_rad_s
from companion.nav.multiposition import TURN_SIGMA_FLOOR_RAD, Position, heading_difference, solve_positions
from companion.nav.rotation import dcm_body_to_ned, rodrigues

G = 9.81


def rest(lat, heading, roll, pitch, bias, noise=1e-9):
    c_nb = dcm_body_to_ned(roll, pitch, heading).T
    w = c_nb @ earth_rate_ned_rad_s(lat) + bias
    f = c_nb @ np.array([0.0, 0.0, -G])
    return w, f, noise**2 * np.eye(3)


def two(lat, h1, h2, bias, att1=(0.0, 0.0), att2=(0.0, 0.0), noise=1e-9, dt=0.0):
    """Two rests and the rotation a gyro integrates between them: the true one, then dt seconds at
    the second rest, where it reads the Earth rate and the bias (what the alignment models)."""
    w1, f1, c1 = rest(lat, h1, *att1, bias, noise)
    w2, f2, c2 = rest(lat, h2, *att2, bias, noise)
    true = dcm_body_to_ned(*att1, h1).T @ dcm_body_to_ned(*att2, h2)  # body 2 -> body 1
    drift = rodrigues((w2 * dt)[None])[0]
    return [Position(w1, f1, c1), Position(w2, f2, c2, true @ drift, dt)]


@settings(max_examples=12, deadline=None)
@given(lat_deg=st.floats(-70, 70), heading_deg=st.floats(0, 360), turn_deg=st.floats(150, 210),
       bx=st.floats(-3e-6, 3e-6), by=st.floats(-3e-6, 3e-6))  # fmt: skip
def test_two_exact_rests_give_the_horizontal_bias_and_the_true_heading(
        lat_deg, heading_deg, turn_deg, bx, by):
    lat, h1 = math.radians(lat_deg), math.radians(heading_deg)
    h2 = h1 + math.radians(turn_deg)
    bias = np.array([bx, by, 0.0])  # horizontal in the (level) body frame
    positions = two(lat, h1, h2, bias, (0.01, -0.02), (-0.015, 0.01), dt=120.0)
    one = gyrocompass(positions[1].omega_b_rad_s, positions[1].f_b_m_s2).heading_rad
    sol = solve_positions(positions, 1.0 * DEG_PER_H_TO_RAD_S)
    # exact data: the truth, to a hundredth of what the data and priors leave unknown
    s_lat, s_hdg = np.sqrt(np.diag(sol.cov_lat_heading))
    assert heading_difference(sol.heading_rad, h2 % (2 * math.pi)) < 1e-2 * s_hdg
    assert abs(sol.lat_rad - lat) < 1e-2 * s_lat
    sigma_b = np.sqrt(np.diag(sol.cov_bias))
    np.testing.assert_array_less(np.abs(sol.bias_rad_s[:2] - bias[:2]), 1e-2 * sigma_b[:2])
    assert sol.turn_rad == pytest.approx(math.radians(min(turn_deg, 360 - turn_deg)), abs=2e-2 * s_hdg)
    # one rest alone takes the bias for Earth rate (unless it is tiny)
    if math.hypot(bx, by) > 1e-7 and abs(lat_deg) < 60:
        assert heading_difference(one, h2) > 10 * heading_difference(sol.heading_rad, h2)


def test_the_vertical_bias_stays_in_the_latitude():
    """b_z keeps its sign in both rests: the latitude is off by b_z cos(lat) / Omega, as with
    one rest; the heading is still right (the turn removed the horizontal bias)."""
    lat, bz = math.radians(45.0), 1e-7
    sol = solve_positions(two(lat, 0.3, 0.3 + math.pi, np.array([2e-7, -1e-7, bz])), 1.0 * DEG_PER_H_TO_RAD_S)
    # level body: z is down, b_z adds to the down component -Omega sin(lat): atan2(up, horizontal)
    # moves by -b_z cos(lat) / Omega to first order, exactly as for one rest
    assert sol.lat_rad - lat == pytest.approx(-bz * math.cos(lat) / EARTH_RATE_RAD_S, rel=0.02)
    assert heading_difference(sol.heading_rad, 0.3 + math.pi) < 1e-6
    # and the posterior says the vertical bias is as unknown as its prior
    assert math.sqrt(sol.cov_bias[2, 2]) == pytest.approx(1.0 * DEG_PER_H_TO_RAD_S, rel=0.01)
    assert math.sqrt(sol.cov_bias[0, 0]) < 0.01 * DEG_PER_H_TO_RAD_S


def monte_carlo_ratio(turn_sigma_rad, *, n, seed, lat_deg, h1, noise, dt, turn_scale_error=None):
    """RMS error / posterior sigma of (lat, heading) over n two-position alignments with gyro noise
    ``noise`` (rad/s) and a measured half turn that carries an error of turn_sigma_rad per axis;
    also the posterior sigmas."""
    rng = np.random.default_rng(seed)
    lat = math.radians(lat_deg)
    sigma_b = 0.02 * DEG_PER_H_TO_RAD_S
    kw = {} if turn_scale_error is None else {"turn_scale_error": turn_scale_error}
    errs, sig = [], None
    for _ in range(n):
        bias = rng.normal(0, sigma_b, 3)
        p1, p2 = two(lat, h1, h1 + math.pi, bias, noise=noise, dt=dt)
        error = rodrigues(rng.normal(0, turn_sigma_rad, 3)[None])[0]  # the measured turn's own
        turn = p2.rotation_from_previous @ error
        p1 = p1._replace(omega_b_rad_s=p1.omega_b_rad_s + rng.normal(0, noise, 3))
        p2 = p2._replace(omega_b_rad_s=p2.omega_b_rad_s + rng.normal(0, noise, 3),
                         rotation_from_previous=turn)
        s = solve_positions([p1, p2], sigma_b, **kw)
        dh = (s.heading_rad - (h1 + math.pi) + math.pi) % (2 * math.pi) - math.pi
        errs.append((s.lat_rad - lat, dh))
        sig = np.sqrt(np.diag(s.cov_lat_heading))
    return np.sqrt((np.array(errs) ** 2).mean(axis=0)) / sig, sig


def test_posterior_sigmas_match_a_monte_carlo():
    ratio, _ = monte_carlo_ratio(3e-4, n=200, seed=4, lat_deg=50.0, h1=1.0, noise=3e-8, dt=300.0)
    assert np.all((ratio > 0.85) & (ratio < 1.15)), ratio


def test_one_rest_or_a_bad_prior_or_no_turn_is_refused():
    w, f, c = rest(0.8, 0.0, 0, 0, np.zeros(3))
    with pytest.raises(ValueError, match="at least two"):
        solve_positions([Position(w, f, c)], 1e-7)
    with pytest.raises(ValueError, match="bias_sigma"):
        solve_positions([Position(w, f, c)] * 2, 0.0)
    with pytest.raises(ValueError, match="rotation measured"):
        solve_positions([Position(w, f, c)] * 2, 1e-7)


def test_a_turn_measured_better_than_the_floor_is_taken_at_the_floor():
    """turn_scale_error 1e-6 of a half turn is 3e-6 rad, below TURN_SIGMA_FLOOR_RAD (1e-4): the
    turn is weighted at the floor. With turn errors of exactly the floor the posterior heading
    sigma matches the Monte Carlo (neither inflated nor too small), and it is the sigma of the
    same alignment with a scale error that puts the turn's sigma at 1e-4 by itself. (The gyro
    noise, 3e-9 rad/s, leaves the turn the largest error of the heading.)"""
    ratio, sig = monte_carlo_ratio(1e-4, turn_scale_error=1e-6, n=120, seed=5, lat_deg=40.0, h1=2.0,
                                   noise=3e-9, dt=200.0)
    assert np.all((ratio > 0.85) & (ratio < 1.15)), ratio
    # both sides of the floor: the turn's sigma is max(floor, scale error x |yaw turned|)
    p1, p2 = two(math.radians(40.0), 2.0, 2.0 + math.pi, np.zeros(3), noise=3e-9, dt=200.0)
    rot = p2.rotation_from_previous
    yaw = abs(math.atan2(rot[1, 0], rot[0, 0]))  # the half turn less the Earth's turn in 200 s

    def heading_sigma(turn_sigma_rad):
        sol = solve_positions([p1, p2], 0.02 * DEG_PER_H_TO_RAD_S, turn_scale_error=turn_sigma_rad / yaw)
        return math.sqrt(sol.cov_lat_heading[1, 1])

    floor = heading_sigma(3e-6)  # the Monte Carlo's setting, at exact data
    assert floor == pytest.approx(sig[1], rel=1e-3)
    assert heading_sigma(0.99e-4) == pytest.approx(floor, rel=1e-9)  # below the floor: the floor
    assert heading_sigma(1.01e-4) > floor * (1 + 2e-3)  # above it: its own, larger sigma
    assert heading_sigma(2e-4) > 1.3 * floor  # the heading's sigma follows the turn's


def test_three_exact_rests_give_the_truth():
    """Three rests 120 deg apart, each reached from the one before by the true rotation: every
    heading, the latitude and the horizontal bias come back."""
    lat, h0 = math.radians(35.0), 0.4
    bias = np.array([2e-7, -1e-7, 0.0])
    heads = [h0, h0 + 2 * math.pi / 3, h0 + 4 * math.pi / 3]
    positions = []
    for k, h in enumerate(heads):
        w, f, c = rest(lat, h, 0.01 * k, -0.01 * k, bias)
        if k == 0:
            positions.append(Position(w, f, c))
            continue
        prev = dcm_body_to_ned(0.01 * (k - 1), -0.01 * (k - 1), heads[k - 1])
        positions.append(Position(w, f, c, prev.T @ dcm_body_to_ned(0.01 * k, -0.01 * k, h), 0.0))
    sol = solve_positions(positions, 1.0 * DEG_PER_H_TO_RAD_S)
    s_lat, s_hdg = np.sqrt(np.diag(sol.cov_lat_heading))
    for got, true in zip(sol.headings_rad, heads, strict=True):
        assert heading_difference(got, true % (2 * math.pi)) < 1e-2 * s_hdg
    assert abs(sol.lat_rad - lat) < 1e-2 * s_lat
    np.testing.assert_allclose(sol.bias_rad_s[:2], bias[:2], rtol=0, atol=1e-2 * np.sqrt(sol.cov_bias[0, 0]))


def test_the_drift_between_rests_is_noise_added_to_each_rests_gyro_covariance():
    """drift_sigma_rad_s d: each rest's gyro covariance C becomes C + d^2 I, and the turn measured
    over dt gains (d dt)^2 per axis, as a rotation variance of its own would (module docstring)."""
    lat = math.radians(50.0)
    p1, p2 = two(lat, 1.0, 1.0 + math.pi, np.zeros(3), noise=3e-8, dt=300.0)
    d = 2e-8
    drifted = solve_positions([p1, p2], 0.02 * DEG_PER_H_TO_RAD_S, drift_sigma_rad_s=d)
    by_hand = solve_positions([p._replace(cov_omega_rad2_s2=p.cov_omega_rad2_s2 + d**2 * np.eye(3))
                               for p in (p1, p2._replace(rotation_var_rad2=(d * 300.0) ** 2))],
                              0.02 * DEG_PER_H_TO_RAD_S)
    np.testing.assert_allclose(drifted.cov_lat_heading, by_hand.cov_lat_heading, rtol=1e-9)
    plain = solve_positions([p1, p2], 0.02 * DEG_PER_H_TO_RAD_S)
    assert drifted.cov_lat_heading[1, 1] > 1.2 * plain.cov_lat_heading[1, 1]  # the drift matters here


def tilted_monte_carlo(level_sigma_rad, *, n, seed):
    """RMS error / posterior sigma of (lat, heading) over n two-position alignments 90 deg apart
    whose accelerometers carry a body-fixed bias of 1 mg per horizontal axis (each rest's level
    tilted by the same 1 mrad in the body frame), the turn measured to 100 ppm."""
    rng = np.random.default_rng(seed)
    lat, h1, h2 = math.radians(50.0), 0.7, 0.7 + math.pi / 2
    noise, sigma_b, dt = 3e-7, 0.3 * DEG_PER_H_TO_RAD_S, 150.0
    errs, sig = [], None
    for _ in range(n):
        p1, p2 = two(lat, h1, h2, rng.normal(0, sigma_b, 3), (0.02, -0.01), (-0.01, 0.03), noise=noise, dt=dt)
        b_f = np.append(rng.normal(0.0, 1e-3, 2), 0.0) * G  # body-fixed: the same in both rests
        turn = p2.rotation_from_previous @ rodrigues(rng.normal(0, 1e-4 * math.pi / 2, 3)[None])[0]
        p1 = p1._replace(omega_b_rad_s=p1.omega_b_rad_s + rng.normal(0, noise, 3), f_b_m_s2=p1.f_b_m_s2 + b_f)
        p2 = p2._replace(omega_b_rad_s=p2.omega_b_rad_s + rng.normal(0, noise, 3), f_b_m_s2=p2.f_b_m_s2 + b_f,
                         rotation_from_previous=turn)
        s = solve_positions([p1, p2], sigma_b, turn_scale_error=1e-4, level_sigma_rad=level_sigma_rad)
        errs.append((s.lat_rad - lat, (s.heading_rad - h2 + math.pi) % (2 * math.pi) - math.pi))
        sig = np.sqrt(np.diag(s.cov_lat_heading))
    return np.sqrt((np.array(errs) ** 2).mean(axis=0)) / sig


def test_the_tilt_an_accelerometer_bias_gives_enters_the_turn():
    """A body-fixed accelerometer bias tilts both rests' level frames by the same body vector e,
    and the predicted turn errs by e - R^T e (module docstring). Counted (level_sigma_rad = 1 mg
    / g), the posterior sigmas match the Monte Carlo; left out, the turn's horizontal residual
    pulls the bias, and the latitude is several of its sigmas off (the heading 1.5)."""
    honest = tilted_monte_carlo(1e-3, n=100, seed=11)
    assert np.all((honest > 0.85) & (honest < 1.15)), honest
    blind = tilted_monte_carlo(0.0, n=40, seed=11)
    assert blind[0] > 3.0 and blind[1] > 1.3, blind


@settings(max_examples=10, deadline=None)
@given(var=st.floats(1e-9, 1e-6), turn_deg=st.floats(90, 270))
def test_the_rotation_noise_adds_to_the_turns_variance_on_every_axis(var, turn_deg):
    """Without tilt, the turn's variance is isotropic: a rotation variance v (the gyro's white noise
    over dt) weighs the turn exactly as a scale error whose own variance were floor^2 + v would."""
    p1, p2 = two(math.radians(45.0), 0.4, 0.4 + math.radians(turn_deg), np.array([1e-7, -2e-7, 0.0]),
                 noise=3e-8, dt=200.0)
    rot = p2.rotation_from_previous
    yaw = abs(math.atan2(rot[1, 0], rot[0, 0]))
    with_noise = solve_positions([p1, p2._replace(rotation_var_rad2=var)], 0.3 * DEG_PER_H_TO_RAD_S,
                                 turn_scale_error=1e-6)
    as_scale = solve_positions([p1, p2], 0.3 * DEG_PER_H_TO_RAD_S,
                               turn_scale_error=math.sqrt(TURN_SIGMA_FLOOR_RAD**2 + var) / yaw)
    np.testing.assert_allclose(with_noise.cov_lat_heading, as_scale.cov_lat_heading, rtol=1e-6)
    np.testing.assert_allclose(with_noise.cov_bias, as_scale.cov_bias, rtol=1e-6)
