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
from companion.nav.multiposition import Position, heading_difference, solve_positions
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


def test_posterior_sigmas_match_a_monte_carlo():
    rng = np.random.default_rng(4)
    lat, h1, noise = math.radians(50.0), 1.0, 3e-8
    sigma_b = 0.02 * DEG_PER_H_TO_RAD_S
    errs, sig = [], None
    for _ in range(200):
        bias = rng.normal(0, sigma_b, 3)
        p1, p2 = two(lat, h1, h1 + math.pi, bias, noise=noise, dt=300.0)
        turn = p2.rotation_from_previous @ rodrigues(rng.normal(0, 3e-4, 3)[None])[0]  # its own error
        p1 = p1._replace(omega_b_rad_s=p1.omega_b_rad_s + rng.normal(0, noise, 3))
        p2 = p2._replace(omega_b_rad_s=p2.omega_b_rad_s + rng.normal(0, noise, 3),
                         rotation_from_previous=turn)
        s = solve_positions([p1, p2], sigma_b)
        dh = (s.heading_rad - (h1 + math.pi) + math.pi) % (2 * math.pi) - math.pi
        errs.append((s.lat_rad - lat, dh))
        sig = np.sqrt(np.diag(s.cov_lat_heading))
    e = np.array(errs)
    ratio = np.sqrt((e**2).mean(axis=0)) / sig
    assert np.all((ratio > 0.85) & (ratio < 1.15)), ratio


def test_one_rest_or_a_bad_prior_or_no_turn_is_refused():
    w, f, c = rest(0.8, 0.0, 0, 0, np.zeros(3))
    with pytest.raises(ValueError, match="at least two"):
        solve_positions([Position(w, f, c)], 1e-7)
    with pytest.raises(ValueError, match="bias_sigma"):
        solve_positions([Position(w, f, c)] * 2, 0.0)
    with pytest.raises(ValueError, match="rotation measured"):
        solve_positions([Position(w, f, c)] * 2, 1e-7)
