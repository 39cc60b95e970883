"""The first-order covariance of a fix against a Monte Carlo of the same input errors."""

import math

import numpy as np
import pytest
from geographiclib.geodesic import Geodesic

from companion.nav import (
    STATE,
    Landmark,
    dcm_body_to_ned,
    earth_rate_ned_rad_s,
    geodesic_longitude,
    gyrocompass,
    latitude,
    radii_of_curvature_m,
    solve_fix,
    specific_force_ned_m_s2,
)

r = math.radians
LAT, LON, HEADING, ROLL, PITCH = r(48.45), r(30.52), r(37.0), r(1.5), r(-2.0)


def truth_vectors():
    c_nb = dcm_body_to_ned(ROLL, PITCH, HEADING).T
    return c_nb @ earth_rate_ned_rad_s(LAT), c_nb @ specific_force_ned_m_s2(LAT)


def sighted_landmark(true_azimuth_deg=-58.0, distance_m=30e3, sigma_bearing_deg=0.01):
    g = Geodesic.WGS84.Direct(math.degrees(LAT), math.degrees(LON), true_azimuth_deg, distance_m)
    bearing = r(true_azimuth_deg) - HEADING
    return Landmark("mast", r(g["lat2"]), r(g["lon2"]), bearing, r(sigma_bearing_deg))


@pytest.fixture(scope="module")
def monte_carlo():
    rng = np.random.default_rng(11)
    w_b, f_b = truth_vectors()
    # Navigation-grade-like errors, small enough for first order: 0.004 deg/h, 25 ug, 0.01 deg.
    a = rng.normal(size=(3, 3))
    cov_w = (r(0.004) / 3600) ** 2 * (np.eye(3) + 0.3 * (a @ a.T) / 3)
    cov_f = (25e-6 * 9.81) ** 2 * np.diag([1.0, 2.0, 0.5])
    lm = sighted_landmark()
    n = 1500
    dw = rng.multivariate_normal(np.zeros(3), cov_w, size=n)
    df = rng.multivariate_normal(np.zeros(3), cov_f, size=n)
    db = rng.normal(0.0, lm.sigma_bearing_rad, size=n)
    out = np.empty((n, 5))
    for k in range(n):
        w, f = w_b + dw[k], f_b + df[k]
        lat = latitude(w, f)
        att = gyrocompass(w, f)
        lon = geodesic_longitude(lm.lat_rad, lm.lon_rad, lat, att.heading_rad + lm.bearing_rad + db[k])
        out[k] = (lat, lon, att.heading_rad, att.roll_rad, att.pitch_rad)
    out[:, 2] = (out[:, 2] - HEADING + math.pi) % (2 * math.pi) - math.pi + HEADING
    return solve_fix(w_b, f_b, cov_w, cov_f, [lm]), out


def test_each_standard_deviation_within_ten_percent(monte_carlo):
    sol, samples = monte_carlo
    empirical = np.cov(samples.T)
    for i, name in enumerate(STATE):
        assert math.sqrt(sol.cov[i, i]) == pytest.approx(math.sqrt(empirical[i, i]), rel=0.10), name


def test_latitude_heading_correlation_is_kept(monte_carlo):
    sol, samples = monte_carlo
    emp = np.corrcoef(samples.T)
    model = sol.cov / np.sqrt(np.outer(np.diag(sol.cov), np.diag(sol.cov)))
    assert model[0, 1] == pytest.approx(emp[0, 1], abs=0.08)  # lat-lon: the point slides on the line
    assert model[0, 2] == pytest.approx(emp[0, 2], abs=0.08)
    assert abs(emp[0, 1]) > 0.5


def test_north_east_metres_and_ellipse(monte_carlo):
    sol, samples = monte_carlo
    m, n = radii_of_curvature_m(sol.lat_rad)
    north = (samples[:, 0] - sol.lat_rad) * m
    east = (samples[:, 1] - sol.lon_rad) * n * math.cos(sol.lat_rad)
    assert sol.sigma_north_m == pytest.approx(north.std(), rel=0.10)
    assert sol.sigma_east_m == pytest.approx(east.std(), rel=0.10)
    c = np.cov(np.vstack([north, east]))
    vals = np.linalg.eigvalsh(c)
    assert sol.ellipse.major_m == pytest.approx(math.sqrt(vals[1]), rel=0.10)
    # The major axis lies along the bearing line (azimuth -58 deg = 122 deg mod 180).
    assert math.degrees(sol.ellipse.azimuth_rad) == pytest.approx(122.0, abs=3.0)


def test_without_landmark_longitude_is_unknown_not_zero():
    w_b, f_b = truth_vectors()
    sol = solve_fix(w_b, f_b, np.eye(3) * 1e-16, np.eye(3) * 1e-8)
    assert math.isnan(sol.lon_rad) and math.isnan(sol.sigma_east_m) and sol.ellipse is None
    assert sol.sigma_north_m > 0


def test_ill_conditioned_landmark_is_reported_and_skipped():
    w_b, f_b = truth_vectors()
    bad = sighted_landmark(true_azimuth_deg=89.9)._replace(name="east-tower")
    good = sighted_landmark()
    sol = solve_fix(w_b, f_b, np.eye(3) * 1e-18, np.eye(3) * 1e-8, [bad, good])
    assert sol.landmark == "mast"
    assert any("east-tower" in p and "ill-conditioned" in p for p in sol.problems)
    sol = solve_fix(w_b, f_b, np.eye(3) * 1e-18, np.eye(3) * 1e-8, [bad])
    assert sol.landmark is None and math.isnan(sol.lon_rad) and sol.problems


def test_bad_covariance_names_the_argument():
    w_b, f_b = truth_vectors()
    with pytest.raises(ValueError, match="cov_omega_rad2_s2 must be positive semi-definite"):
        solve_fix(w_b, f_b, -np.eye(3), np.eye(3))
    with pytest.raises(ValueError, match="cov_f_m2_s4 must be a 3x3"):
        solve_fix(w_b, f_b, np.eye(3), np.eye(2))
