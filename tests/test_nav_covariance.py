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


def test_correlation_and_minor_axis_match_the_monte_carlo(monte_carlo):
    sol, samples = monte_carlo
    m, n = radii_of_curvature_m(sol.lat_rad)
    north = (samples[:, 0] - sol.lat_rad) * m
    east = (samples[:, 1] - sol.lon_rad) * n * math.cos(sol.lat_rad)
    assert sol.corr_north_east == pytest.approx(np.corrcoef(north, east)[0, 1], abs=0.03)
    assert abs(sol.corr_north_east) > 0.5  # the point slides along the bearing line: not 0
    vals = np.linalg.eigvalsh(np.cov(np.vstack([north, east])))
    assert sol.ellipse.minor_m == pytest.approx(math.sqrt(vals[0]), rel=0.10)


def test_north_sigma_without_a_landmark_is_the_latitude_scatter_in_metres(monte_carlo):
    sol, samples = monte_carlo
    w_b, f_b = truth_vectors()
    rng = np.random.default_rng(11)
    a = rng.normal(size=(3, 3))  # the fixture's input covariances, drawn from the same seed
    cov_w = (r(0.004) / 3600) ** 2 * (np.eye(3) + 0.3 * (a @ a.T) / 3)
    cov_f = (25e-6 * 9.81) ** 2 * np.diag([1.0, 2.0, 0.5])
    alone = solve_fix(w_b, f_b, cov_w, cov_f)
    m, _ = radii_of_curvature_m(sol.lat_rad)
    assert alone.sigma_north_m == pytest.approx(m * samples[:, 0].std(), rel=0.10)
    assert alone.sigma_north_m == pytest.approx(sol.sigma_north_m, rel=1e-9)  # the landmark adds no latitude


@pytest.mark.parametrize(("var_n", "var_e", "corr"), [(0.04, 0.01, 0.5), (0.0025, 0.09, -0.8),
                                                       (0.3, 0.3, 0.0), (4e6, 1e4, 0.3), (0.0, 0.01, 0.0)])
def test_ellipse_axes_and_azimuth_by_hand_down_to_centimetres(var_n, var_e, corr):
    """horizontal_metres against the eigen-decomposition of a 2x2 covariance written out: semi-axes
    sqrt((a + c)/2 +- sqrt(((a - c)/2)^2 + b^2)), azimuth atan2(2b, a - c) / 2 (from north)."""
    from companion.nav.solution import horizontal_metres

    lat = r(48.0)
    m, n = radii_of_curvature_m(lat)
    b = corr * math.sqrt(var_n * var_e)
    to_rad = np.diag([1 / m, 1 / (n * math.cos(lat))])
    sn, se, c, ell = horizontal_metres(lat, to_rad @ np.array([[var_n, b], [b, var_e]]) @ to_rad)
    half = math.hypot((var_n - var_e) / 2, b)
    assert sn == pytest.approx(math.sqrt(var_n), rel=1e-12)
    assert se == pytest.approx(math.sqrt(var_e), rel=1e-12)
    assert c == pytest.approx(corr, abs=1e-12)
    assert ell.major_m == pytest.approx(math.sqrt((var_n + var_e) / 2 + half), rel=1e-9)
    assert ell.minor_m == pytest.approx(math.sqrt((var_n + var_e) / 2 - half), rel=1e-9)
    if half > 0:
        assert ell.azimuth_rad == pytest.approx((math.atan2(2 * b, var_n - var_e) / 2) % math.pi, abs=1e-9)


def _fix_with_metric_cov(cov_ne_m2, lat_deg=48.0, lon_deg=30.0):
    """A FixSolution at (lat, lon) whose horizontal covariance is cov_ne_m2 (north, east, m^2)."""
    from companion.nav.solution import FixSolution, horizontal_metres

    lat = r(lat_deg)
    m, n = radii_of_curvature_m(lat)
    to_rad = np.diag([1 / m, 1 / (n * math.cos(lat))])
    cov = np.zeros((5, 5))
    cov[:2, :2] = to_rad @ cov_ne_m2 @ to_rad
    sn, se, c, ell = horizontal_metres(lat, cov[:2, :2])
    return FixSolution(lat, r(lon_deg), 0.0, 0.0, 0.0, cov, sn, se, c, ell, "a", 0.0, ())


@pytest.mark.parametrize("ranged", [True, False])
def test_curvature_noise_is_k_kappa_sigma_major_squared_across_the_ellipse(ranged):
    """curvature_noise_m2: a line's curvature kappa puts the truth kappa L^2 / 2 off the tangent at a
    distance L along it; the added 1-sigma, along the minor axis, is CURVATURE_K (4) kappa
    sigma_major^2. kappa = 1 / r for a range circle of radius r; for two sighted landmarks the
    circle through the vehicle and both (inscribed angle): landmarks 2 km away at azimuths 30 and
    120 deg make a right angle there, so that circle's diameter is their 2.83 km distance."""
    from companion.nav.solution import curvature_noise_m2

    major, minor, az = 40.0, 5.0, r(30.0)  # m, m, azimuth of the major axis
    u = np.array([math.cos(az), math.sin(az)])
    v = np.array([-math.sin(az), math.cos(az)])
    sol = _fix_with_metric_cov(major**2 * np.outer(u, u) + minor**2 * np.outer(v, v))
    north = Geodesic.WGS84.Direct(48.0, 30.0, 30.0, 2000.0)
    east = Geodesic.WGS84.Direct(48.0, 30.0, 120.0, 2000.0)
    lm_n = Landmark("n", r(north["lat2"]), r(north["lon2"]), 0.0, 1e-4)
    lm_e = Landmark("e", r(east["lat2"]), r(east["lon2"]), 0.0, 1e-4)
    if ranged:
        lms, kappa = [lm_n._replace(range_m=2000.0, sigma_range_m=1.0)], 1 / 2000.0
    else:
        lms, kappa = [lm_n, lm_e], 1 / (math.hypot(2000.0, 2000.0) / 2)
    added = curvature_noise_m2(sol, lms)
    np.testing.assert_allclose(added, (4.0 * kappa * major**2) ** 2 * np.outer(v, v), rtol=2e-3, atol=1e-9)
    assert not curvature_noise_m2(sol, [lm_n]).any()  # one unranged line: nothing (the ray's case)


def test_the_curvature_is_that_of_the_most_curved_circle_of_any_pair_of_landmarks():
    """Four sighted landmarks: the two 2 km away at azimuths 30 and 120 deg (listed first and
    third) make a right angle at the vehicle, their circle's diameter their 2.83 km distance;
    every other pair, with a landmark 20 km away, lies on a circle of 15 km radius or more. The
    added 1-sigma is 4 kappa sigma_major^2 with that pair's kappa, wherever it sits in the list."""
    from companion.nav.solution import curvature_noise_m2

    major, minor, az = 40.0, 5.0, r(30.0)
    u = np.array([math.cos(az), math.sin(az)])
    v = np.array([-math.sin(az), math.cos(az)])
    sol = _fix_with_metric_cov(major**2 * np.outer(u, u) + minor**2 * np.outer(v, v))

    def lm(name, azimuth_deg, distance_m):
        g = Geodesic.WGS84.Direct(48.0, 30.0, azimuth_deg, distance_m)
        return Landmark(name, r(g["lat2"]), r(g["lon2"]), 0.0, 1e-4)

    lms = [lm("n", 30.0, 2000.0), lm("far-a", 200.0, 20e3), lm("e", 120.0, 2000.0), lm("far-b", 300.0, 20e3)]
    kappa = 1 / (math.hypot(2000.0, 2000.0) / 2)
    want = (4.0 * kappa * major**2) ** 2 * np.outer(v, v)
    for order in ([0, 1, 2, 3], [0, 2, 1, 3], [1, 0, 3, 2], [3, 1, 2, 0]):
        added = curvature_noise_m2(sol, [lms[i] for i in order])
        np.testing.assert_allclose(added, want, rtol=2e-3, atol=1e-9)
