"""One unranged landmark as a ray (issue 17, item 4), judged by simulated truth: the inertial vectors
drawn from their own covariance about a true rest, the landmark placed from the truth with
geographiclib's Direct and sighted from it with a drawn bearing error, every fix's error measured
with geographiclib's Inverse along and across its own ellipse.

Coverage bounds are binomial: 3 standard deviations of the fraction about 68.27 % and 95.45 %.
"""

import math
import re

import numpy as np
import pytest
from helpers_landmark import COV_F, COV_W, GEOD, HEADING, ellipse_errors, metric_cov, place, vectors
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st

from companion.nav import latitude, radii_of_curvature_m, solve_fix, solve_fused
from companion.nav.fusion import W_TEST_CRITICAL

P1, P2 = 0.6827, 0.9545  # 1- and 2-sigma coverage of a Gaussian, one axis
C1, C2 = -2.0 * math.log(1.0 - P1), -2.0 * math.log(1.0 - P2)  # the same for the 2-D Mahalanobis
AZIMUTHS = st.floats(0, 360).filter(lambda a: abs(math.cos(math.radians(a))) > 0.3)  # 17 deg off the parallel
SITE = (50.4501, 30.5234)  # issue 17: a landmark 4.2 km away at azimuth 311 deg, 0.01 deg bearing


def bound(p: float, n: int) -> float:
    return 3.0 * math.sqrt(p * (1.0 - p) / n)


def cov_w_for(lat_deg: float, lat_sigma_m: float) -> np.ndarray:
    """The gyro covariance that gives this latitude 1-sigma (the gyrocompass alone, no landmark)."""
    w, f = vectors(lat_deg)
    s = solve_fused(w, f, COV_W, COV_F, []).solution.sigma_north_m
    return COV_W * (lat_sigma_m / s) ** 2


def beyond_parallel(lm, w, f, azimuth_deg) -> bool:
    """Does the inertial latitude lie beyond the landmark's parallel, seen along the sighting?"""
    return (lm.lat_rad - latitude(w, f)) * math.cos(math.radians(azimuth_deg)) < 0


class Tally:
    def __init__(self):
        self.z, self.rejected, self.beyond, self.n = [], [], 0, 0

    def add(self, fused, lat, lon):
        self.n += 1
        sol = fused.solution
        if math.isfinite(sol.lon_rad):
            self.z.append(ellipse_errors(sol, lat, lon))
        else:
            self.rejected.append(sol.problems)

    def fractions(self):
        z = np.array(self.z)
        major, minor, d2 = np.abs(z[:, 0]), np.abs(z[:, 1]), z[:, 2]
        return {
            "major": (np.mean(major < 1), np.mean(major < 2)),
            "minor": (np.mean(minor < 1), np.mean(minor < 2)),
            "2-D": (np.mean(d2 < C1), np.mean(d2 < C2)),
            "worst": float(max(major.max(), minor.max())),
        }


def assert_rejections_are_the_w_test(t: Tally):
    for problems in t.rejected:
        assert any("the latitude and the sighting disagree" in p and f"|w| > {W_TEST_CRITICAL:g}" in p
                   for p in problems), problems


def rest_at(rng, lat, lon, azimuth, distance, cov_w):
    w0, f0 = vectors(lat)
    w, f = rng.multivariate_normal(w0, cov_w), rng.multivariate_normal(f0, COV_F)
    lm = place("mast", lat, lon, azimuth, distance, bearing_error_deg=rng.normal(0.0, 0.01))
    return w, f, lm


def test_issue_17_site_every_rest_gets_an_honest_longitude():
    """Before the ray, 12 % of these rests got no longitude (the latitude's 2.3 km 1-sigma puts the
    parallel beyond the landmark) and 7 % of the others lay beyond 4 sigma across the line (up to
    1,650; 1000 rests).

    The major axis (the horizontal sigma) covers as a Gaussian at 1 sigma; at 2 sigma it may cover
    more: a fix held at the landmark is 4.2 km / 3.5 km = 1.2 along-track sigmas from the truth.
    Across the line no ellipse can be calibrated here and also rarely 4 sigma out: with the along-track
    sigma near the distance, the cross-track error (distance x azimuth error) is unknown by a factor
    of two, so the cross-track axis is taken at the far end of the along-track 2-sigma interval and
    covers more than 68 % (companion.nav.ray)."""
    rng = np.random.default_rng(17)
    lat, lon = SITE
    cov_w = cov_w_for(lat, 2300.0)
    t = Tally()
    for _ in range(400):
        w, f, lm = rest_at(rng, lat, lon, 311.0, 4200.0, cov_w)
        t.beyond += beyond_parallel(lm, w, f, 311.0)
        t.add(solve_fused(w, f, cov_w, COV_F, [lm]), lat, lon)
    assert t.beyond >= 0.05 * t.n  # the cases the paper cannot solve are there...
    assert_rejections_are_the_w_test(t)
    assert len(t.rejected) <= 2  # ...and get a longitude (a 4.5-sigma latitude error is rejected)
    n = len(t.z)
    c = t.fractions()
    assert abs(c["major"][0] - P1) <= bound(P1, n), c
    assert c["major"][1] >= P2 - bound(P2, n), c
    for axis in ("minor", "2-D"):
        assert c[axis][0] >= P1 - bound(P1, n) and c[axis][1] >= P2 - bound(P2, n), c
    assert c["worst"] < 4.0, c


def test_where_the_along_track_sigma_is_small_against_the_distance_nothing_is_inflated():
    """40 km and a 310 m latitude 1-sigma (the along-track sigma 1/80 of the distance): the ray is
    the paper's line and its ellipse covers as a Gaussian along, across and in two dimensions."""
    rng = np.random.default_rng(40)
    lat, lon = 45.0, -70.0
    cov_w = cov_w_for(lat, 310.0)
    t = Tally()
    for _ in range(400):
        w, f, lm = rest_at(rng, lat, lon, 230.0, 40e3, cov_w)
        t.add(solve_fused(w, f, cov_w, COV_F, [lm]), lat, lon)
    assert not t.rejected
    n = len(t.z)
    c = t.fractions()
    for axis in ("major", "minor", "2-D"):
        assert abs(c[axis][0] - P1) <= bound(P1, n) and abs(c[axis][1] - P2) <= bound(P2, n), (axis, c)
    assert c["worst"] < 4.0, c


def test_random_sites_distances_and_azimuths():
    """One rest at each of 400 random places (latitudes to 65 deg, landmarks 1-30 km at azimuths at
    least 12 deg from the parallel), navigation grade: no fix beyond 4 sigma, none over-confident."""
    rng = np.random.default_rng(400)
    t = Tally()
    for _ in range(400):
        lat, lon = rng.uniform(-65.0, 65.0), rng.uniform(-180.0, 180.0)
        azimuth = rng.uniform(0.0, 360.0)
        while abs(math.cos(math.radians(azimuth))) < 0.2:
            azimuth = rng.uniform(0.0, 360.0)
        distance = math.exp(rng.uniform(math.log(1e3), math.log(30e3)))
        w, f, lm = rest_at(rng, lat, lon, azimuth, distance, COV_W)
        t.beyond += beyond_parallel(lm, w, f, azimuth)
        t.add(solve_fused(w, f, COV_W, COV_F, [lm]), lat, lon)
    assert t.beyond >= 0.02 * t.n
    assert_rejections_are_the_w_test(t)
    assert len(t.rejected) <= 2
    n = len(t.z)
    c = t.fractions()
    for axis in ("major", "minor", "2-D"):
        assert c[axis][0] >= P1 - bound(P1, n) and c[axis][1] >= P2 - bound(P2, n), (axis, c)
    assert c["major"][0] <= P1 + bound(P1, n), c  # the horizontal sigma is not inflated
    assert c["worst"] < 4.0, c


def along_sigma_m(lat_deg, azimuth_deg, cov_w):
    """The paper's along-track 1-sigma: the latitude's, stretched by sec A along the bearing line."""
    w, f = vectors(lat_deg)
    sigma_north_m = solve_fused(w, f, cov_w, COV_F, []).solution.sigma_north_m
    return sigma_north_m / abs(math.cos(math.radians(azimuth_deg)))


def shifted_rest(lat, lon, azimuth, distance, k, cov_w):
    """The inertial vectors of a rest whose latitude error moves the paper's point k along-track
    sigmas along the line (negative: toward the landmark and past it), with no other error."""
    m, _ = radii_of_curvature_m(math.radians(lat))
    sigma_t = along_sigma_m(lat, azimuth, cov_w)
    # the paper's point: t0 = distance - (lat_inertial - lat) M / cos A along the line from the landmark
    dlat_deg = math.degrees(-k * sigma_t * math.cos(math.radians(azimuth)) / m)
    w, f = vectors(lat + dlat_deg)
    return w, f, sigma_t


@settings(max_examples=40, deadline=None)
@given(lat=st.floats(-60, 60), azimuth=AZIMUTHS, distance=st.floats(500.0, 20e3), k=st.floats(-8.0, 3.0),
       reach=st.floats(1.05, 3.0))
def test_the_ray_says_disagree_only_when_the_w_test_does(lat, azimuth, distance, k, reach):
    """The paper's point lies at t0 = distance + k sigma_t (signed, from the landmark). The constraint
    0 < t <= max_range_m is rejected exactly when t0 lies more than 3.29 sigma_t beyond either end;
    otherwise the fix is on the ray and no farther from the truth than the paper's point."""
    lon = 20.0
    max_range = reach * distance
    w, f, sigma_t = shifted_rest(lat, lon, azimuth, distance, k, COV_W)
    t0 = distance + k * sigma_t
    expect_w = t0 / sigma_t if t0 < 0 else (t0 - max_range) / sigma_t if t0 > max_range else 0.0
    assume(abs(abs(expect_w) - W_TEST_CRITICAL) > 0.05)  # 1 % of sigma_t: the plane's t0 is that good
    lm = place("mast", lat, lon, azimuth, distance)._replace(max_range_m=max_range)
    fused = solve_fused(w, f, COV_W, COV_F, [lm])
    sol = fused.solution
    if abs(expect_w) > W_TEST_CRITICAL:
        assert math.isnan(sol.lon_rad) and sol.landmark is None
        (words,) = [p for p in sol.problems if "the latitude and the sighting disagree" in p]
        said = float(re.search(r"\(w = (-?[0-9.]+), ", words).group(1))
        assert said == pytest.approx(expect_w, abs=0.06), words  # printed to 0.1
        return
    assert math.isfinite(sol.lon_rad) and sol.landmark == "mast"
    (ray,) = [x for x in fused.residuals if x.kind == "ray"]
    assert ray.w == pytest.approx(expect_w, abs=0.02)
    z_major, _, _ = ellipse_errors(sol, lat, lon)
    assert abs(z_major) <= abs(k) + 0.02  # the projection on the ray never moves it away from the truth
    # on the ray: the landmark ahead along the sighted azimuth, at most max_range_m away
    to_landmark = GEOD.Inverse(math.degrees(sol.lat_rad), math.degrees(sol.lon_rad), math.degrees(lm.lat_rad),
                               math.degrees(lm.lon_rad))
    assert to_landmark["s12"] <= max_range + 1e-3
    if to_landmark["s12"] > 1.0:
        sighted = math.radians(azimuth) - (sol.heading_rad - math.radians(HEADING))  # error-free bearing
        # to first order: the regression on t that moves the heading keeps the bearing linearised
        assert abs(math.sin(math.radians(to_landmark["azi1"]) - sighted)) < 0.05 * lm.sigma_bearing_rad
    if t0 < 0:  # held at the end of the ray
        assert to_landmark["s12"] < 1.0


@settings(max_examples=30, deadline=None)
@example(lat=SITE[0], azimuth=311.0, distance=4200.0, k=-2.0)  # issue 17: the estimate 290 m from it
@given(lat=st.floats(-60, 60), azimuth=AZIMUTHS, distance=st.floats(500.0, 20e3), k=st.floats(-2.0, 2.0))
def test_the_cross_track_sigma_covers_every_distance_within_two_along_track_sigmas(lat, azimuth, distance, k):
    """Issue 17: an estimate 283 m from the landmark, the vehicle 4.2 km from it, and a 0.18 m minor
    axis. Across the line of sight the error of a vehicle at distance d is d x (the azimuth error),
    1-sigma d sqrt(sigma_heading^2 + sigma_bearing^2); wherever the latitude error puts the estimate
    (within 2 along-track sigmas of the truth), the fix's cross-track sigma is at least that."""
    lon = 20.0
    w, f, sigma_t = shifted_rest(lat, lon, azimuth, distance, k, COV_W)
    lm = place("mast", lat, lon, azimuth, distance)
    sol = solve_fused(w, f, COV_W, COV_F, [lm]).solution
    assert math.isfinite(sol.lon_rad)
    sigma_heading = solve_fused(w, f, COV_W, COV_F, []).solution.sigma("heading")
    needed = distance * math.hypot(sigma_heading, lm.sigma_bearing_rad)
    a = sol.azimuth_rad
    across = np.array([-math.sin(a), math.cos(a)])
    assert math.sqrt(across @ metric_cov(sol) @ across) >= 0.99 * needed
    # the paper's is taken at the estimate's distance: in proportion to it, too small for k < 0
    paper = solve_fix(w, f, COV_W, COV_F, [lm])
    exact = solve_fix(*vectors(lat), COV_W, COV_F, [lm])  # no latitude error: at the true distance
    if paper.landmark is not None and exact.landmark is not None:
        ratio = math.sqrt((across @ metric_cov(paper) @ across) / (across @ metric_cov(exact) @ across))
        assert ratio == pytest.approx((distance + k * sigma_t) / distance, rel=0.01, abs=1e-3)


@pytest.mark.parametrize(("lat", "azimuth", "distance"), [(-80.0, 92.8671875, 30990.0), (60.0, 89.0, 60e3)])
def test_a_line_that_turns_back_across_the_latitude_within_range_is_ambiguous(lat, azimuth, distance):
    """Near +-90 deg far from the landmark the line of position turns back in latitude (the meridians
    converge); when both stretches come within the latitude's sigmas, two points of the ray see the
    landmark at this azimuth (the paper's path finds the second point on the parallel, 51 and 9 km
    away): no longitude, in words. With max_range_m short of the turn the ray is one stretch."""
    w, f = vectors(lat)
    lm = place("mast", lat, 0.0, azimuth, distance)
    assert solve_fix(w, f, COV_W, COV_F, [lm]).landmark is None  # the paper's path: ambiguous too
    sol = solve_fused(w, f, COV_W, COV_F, [lm]).solution
    assert math.isnan(sol.lon_rad)
    assert any("turns back in latitude" in p and "ambiguous" in p for p in sol.problems), sol.problems
    near = solve_fused(w, f, COV_W, COV_F, [lm._replace(max_range_m=1.05 * distance)]).solution
    assert math.isfinite(near.lon_rad) and not near.problems
    z_major, z_minor, _ = ellipse_errors(near, lat, 0.0)
    assert max(abs(z_major), abs(z_minor)) < 1e-3  # error-free inputs: the truth
