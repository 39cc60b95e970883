"""The least-squares fix from every observation, judged by independent truth: landmarks placed with
geographiclib's Direct from a true position, bearings and ranges computed from that truth with seeded
noise, the inertial vectors perturbed by draws from their own covariance."""

import math

import numpy as np
import pytest
from helpers_landmark import COV_F, COV_W, GEOD, HEADING, error_ne, metric_cov, place, r, vectors
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.nav import (
    IllConditionedError,
    Landmark,
    geodesic_longitude,
    horizontal_distance_m,
    radii_of_curvature_m,
    rest_time_to_sigma_s,
    solve_fix,
    solve_fused,
)
from companion.nav.constants import DEG_PER_H_TO_RAD_S, WGS84_A_M, WGS84_E2
from companion.nav.fusion import W_TEST_CRITICAL


def noisy_vectors(rng, lat_deg):
    w, f = vectors(lat_deg)
    return rng.multivariate_normal(w, COV_W), rng.multivariate_normal(f, COV_F)


@settings(max_examples=25, deadline=None)
@given(
    lat=st.floats(-70, 70),
    azimuth=st.floats(-180, 180).filter(lambda a: abs(math.cos(r(a))) > 0.2),
    distance=st.floats(1e3, 50e3),
)
def test_one_landmark_without_range_is_the_papers_answer(lat, azimuth, distance):
    """The square system (no redundancy) reproduces solve_fix (eq. 7/9/11 on the geodesic) where the
    paper's point lies on the ray: the same point and covariance, but for the cross-track spread,
    which is taken at the far end of the along-track 2-sigma interval instead of at the point."""
    w, f = vectors(lat)
    lm = place("mast", lat, 30.0, azimuth, distance)
    ref = solve_fix(w, f, COV_W, COV_F, [lm])
    fused = solve_fused(w, f, COV_W, COV_F, [lm])
    sol = fused.solution
    if ref.landmark is None:  # the paper's path refuses: so does the fusion, for the same reason
        assert sol.landmark is None and sol.problems == ref.problems
        return
    assert sol.lat_rad == pytest.approx(ref.lat_rad, abs=1e-12)
    assert sol.lon_rad == pytest.approx(ref.lon_rad, abs=1e-11)  # 0.06 mm
    assert sol.heading_rad == pytest.approx(ref.heading_rad, abs=1e-12)
    sd = np.sqrt(np.diag(ref.cov))
    np.testing.assert_allclose(sol.cov[2:, :] / np.outer(sd[2:], sd), ref.cov[2:, :] / np.outer(sd[2:], sd),
                               atol=1e-6)
    # the lat/lon block in the frame of the line of sight: along it the same; across it the paper's
    # spread (distance x azimuth sigma) taken at distance + 2 along-track sigmas (the major axis),
    # at most the landmark's max_range_m
    rot = np.array([[math.cos(ref.azimuth_rad), math.sin(ref.azimuth_rad)],
                    [-math.sin(ref.azimuth_rad), math.cos(ref.azimuth_rad)]])
    got, want = rot @ metric_cov(sol) @ rot.T, rot @ metric_cov(ref) @ rot.T
    assert got[0, 0] == pytest.approx(want[0, 0], rel=1e-5)
    reach = min(distance + 2.0 * ref.ellipse.major_m, lm.max_range_m)
    assert math.sqrt(got[1, 1]) == pytest.approx(math.sqrt(want[1, 1]) * reach / distance, rel=1e-3)
    assert sol.ellipse.major_m == pytest.approx(ref.ellipse.major_m, rel=1e-5)
    assert fused.landmarks_used == ("mast",) and sol.landmark == "mast"
    assert all(math.isnan(x.w) for x in fused.residuals if x.kind == "bearing")  # no redundancy
    assert [(x.kind, x.w) for x in fused.residuals if x.kind == "ray"] == [("ray", 0.0)]  # on the ray


def test_three_landmarks_a_few_km_away_fix_the_position_to_metres():
    """Issue 12: 3-5 km at well-spread azimuths, 0.01 deg bearings: 1-sigma <= 20 m, within 4 sigma."""
    rng = np.random.default_rng(12)
    lat, lon = 49.84, 24.03
    for _ in range(5):
        w, f = noisy_vectors(rng, lat)
        lms = [place(name, lat, lon, az, d, bearing_error_deg=rng.normal(0, 0.01))
               for name, az, d in (("church", 20.0, 3000.0), ("mast", 140.0, 4000.0),
                                   ("tower", 255.0, 5000.0))]
        fused = solve_fused(w, f, COV_W, COV_F, lms)
        sol = fused.solution
        assert sorted(fused.landmarks_used) == ["church", "mast", "tower"] and not sol.problems
        assert sol.ellipse.major_m <= 20.0
        e = np.array(error_ne(sol, lat, lon))
        assert math.sqrt(e @ np.linalg.solve(metric_cov(sol), e)) < 4.0
        # the heading, now seen through three bearings, is far better than the gyrocompass' 0.03 deg
        assert math.degrees(sol.sigma("heading")) < 0.01
        assert abs(math.degrees(sol.heading_rad) - HEADING) < 4 * math.degrees(sol.sigma("heading"))


def test_one_ranged_landmark_fixes_the_position_to_its_range_and_bearing():
    """sigma ~ sqrt((d sigma_azimuth)^2 + sigma_range^2), sigma_azimuth from bearing and heading."""
    lat, lon, d = 48.45, 30.52, 3800.0
    w, f = vectors(lat)
    lm = place("mast", lat, lon, 75.0, d, sigma_range_m=2.0)
    fused = solve_fused(w, f, COV_W, COV_F, [lm])
    sol = fused.solution
    ref = solve_fix(w, f, COV_W, COV_F, [lm._replace(range_m=None, sigma_range_m=None)])
    sigma_az = math.hypot(r(0.01), ref.sigma("heading"))
    expected = math.hypot(d * sigma_az, 2.0)
    assert sol.ellipse.major_m <= 20.0
    assert math.hypot(sol.ellipse.major_m, sol.ellipse.minor_m) == pytest.approx(expected, rel=0.05)
    assert ref.ellipse.major_m > 100 * sol.ellipse.major_m  # what the range is worth
    assert max(map(abs, error_ne(sol, lat, lon))) < 0.01  # error-free inputs: the truth itself


def test_the_range_turns_a_10_km_one_landmark_fix_into_metres():
    """The issue's measurement: navigation grade at 49.84 N, one landmark 3.5 km at azimuth 75 deg.
    Without the range the point slides along the bearing line, east by tan(A) per metre of latitude
    error (eq. 11's second term): ~10 km 1-sigma; with a 2 m range it is metres, and right."""
    lat, lon = 49.84, 24.03
    cov_w = COV_W + (0.0042 * DEG_PER_H_TO_RAD_S) ** 2 * np.eye(3)  # + 10 min of 0.002 deg/sqrt(h) ARW
    rng = np.random.default_rng(4984)
    w, f = vectors(lat)
    w, f = rng.multivariate_normal(w, cov_w), rng.multivariate_normal(f, COV_F)
    bare = place("mast", lat, lon, 75.0, 3500.0)
    one = solve_fix(w, f, cov_w, COV_F, [bare])
    ranged = solve_fused(w, f, cov_w, COV_F, [place("mast", lat, lon, 75.0, 3500.0, sigma_range_m=2.0,
                                                      range_error_m=1.3)]).solution
    m, _ = radii_of_curvature_m(r(lat))
    slide = math.hypot(1, math.tan(r(75)))  # the point moves along the line: sec A per metre north
    assert one.ellipse.major_m == pytest.approx(m * one.sigma("lat") * slide, rel=0.02)
    assert one.ellipse.major_m > 7e3
    assert ranged.ellipse.major_m < 20.0
    e = np.array(error_ne(ranged, lat, lon))
    assert math.sqrt(e @ np.linalg.solve(metric_cov(ranged), e)) < 4.0


def test_monte_carlo_normalized_errors_have_unit_rms():
    """200 draws of every input error on one geometry (two bearings and a ranged landmark): the
    normalized horizontal errors scatter as the reported covariance says (NEES mean ~ 2)."""
    rng = np.random.default_rng(200)
    lat, lon = 45.0, 10.0
    nees, z = [], []
    for _ in range(200):
        w, f = noisy_vectors(rng, lat)
        lms = [
            place("a", lat, lon, 10.0, 3000.0, bearing_error_deg=rng.normal(0, 0.02), sigma_deg=0.02),
            place("b", lat, lon, 120.0, 4500.0, bearing_error_deg=rng.normal(0, 0.02), sigma_deg=0.02),
            place("c", lat, lon, 230.0, 4000.0, bearing_error_deg=rng.normal(0, 0.02), sigma_deg=0.02,
                  sigma_range_m=3.0, range_error_m=rng.normal(0, 3.0)),
        ]
        sol = solve_fused(w, f, COV_W, COV_F, lms, w_critical=math.inf).solution
        e = np.array(error_ne(sol, lat, lon))
        c = metric_cov(sol)
        nees.append(e @ np.linalg.solve(c, e))
        z.extend(e / np.sqrt(np.diag(c)))
    assert np.mean(nees) == pytest.approx(2.0, rel=0.2)
    assert math.sqrt(np.mean(np.square(z))) == pytest.approx(1.0, abs=0.12)


def test_a_sighting_that_disagrees_is_named_and_left_out():
    lat, lon = 49.84, 24.03
    rng = np.random.default_rng(7)
    w, f = noisy_vectors(rng, lat)
    # five bearings: position and heading take three, redundancy 2 (with four, see the next test)
    lms = [place(name, lat, lon, az, d, bearing_error_deg=err)
           for name, az, d, err in (("church", 20.0, 3000.0, 0.004), ("mast", 110.0, 4000.0, -0.006),
                                    ("tower", 200.0, 5000.0, 0.003), ("chimney", 300.0, 3500.0, 0.5),
                                    ("bridge", 250.0, 4500.0, -0.008))]
    fused = solve_fused(w, f, COV_W, COV_F, lms)
    sol = fused.solution
    assert "chimney" not in fused.landmarks_used and len(fused.landmarks_used) == 4
    assert any(p.startswith("landmark 'chimney' left out: its bearing disagrees with the rest by")
               and f"|w| > {W_TEST_CRITICAL:g}" in p for p in sol.problems), sol.problems
    assert not fused.conflicts
    assert all(abs(x.w) <= W_TEST_CRITICAL for x in fused.residuals)
    e = np.array(error_ne(sol, lat, lon))
    assert math.sqrt(e @ np.linalg.solve(metric_cov(sol), e)) < 4.0
    # with the chimney kept the fix is pulled tens of metres off
    kept = solve_fused(w, f, COV_W, COV_F, lms, w_critical=math.inf).solution
    assert math.hypot(*error_ne(kept, lat, lon)) > 10 * math.hypot(*error_ne(sol, lat, lon))


def test_a_disagreement_that_cannot_be_pinned_on_one_sighting_is_a_conflict():
    """Four bearings: position and heading take three, redundancy 1 (the inertial priors are weak
    against 0.01 deg bearings), so every w is the same: nothing is left out, the conflict is said."""
    lat, lon = 49.84, 24.03
    w, f = vectors(lat)
    lms = [place(name, lat, lon, az, d, bearing_error_deg=err)
           for name, az, d, err in (("church", 20.0, 3000.0, 0.0), ("mast", 110.0, 4000.0, 0.0),
                                    ("tower", 200.0, 5000.0, 0.0), ("chimney", 300.0, 3500.0, 0.5))]
    fused = solve_fused(w, f, COV_W, COV_F, lms)
    assert len(fused.landmarks_used) == 4
    assert fused.conflicts and "cannot tell which one is wrong" in fused.conflicts[0]


def test_an_inertial_latitude_that_disagrees_with_the_landmarks_is_a_conflict():
    lat, lon = 45.0, 30.0
    w, f = vectors(lat + 0.2)  # 22 km: a gyro bias far beyond the configured 0.003 deg/h
    lms = [place(n, lat, lon, az, 4000.0) for n, az in (("a", 0.0), ("b", 120.0), ("c", 240.0))]
    fused = solve_fused(w, f, COV_W, COV_F, lms)
    assert any("the inertial latitude disagrees with the landmarks" in c for c in fused.conflicts)
    assert math.hypot(*error_ne(fused.solution, lat, lon)) < 5.0  # the landmarks still place it


def test_landmarks_on_one_line_along_the_parallel_give_no_longitude_in_words():
    lat, lon = 45.0, 30.0
    w, f = vectors(lat)
    lms = [place("east", lat, lon, 89.9, 4000.0), place("west", lat, lon, 269.9, 5000.0)]
    sol = solve_fused(w, f, COV_W, COV_F, lms).solution
    assert math.isnan(sol.lon_rad) and sol.landmark is None and sol.ellipse is None
    assert any("lie on one line through the vehicle" in p and "along the latitude parallel" in p
               and "longitude" in p for p in sol.problems), sol.problems
    # a range along that line fixes it
    lms[0] = place("east", lat, lon, 89.9, 4000.0, sigma_range_m=2.0)
    sol = solve_fused(w, f, COV_W, COV_F, lms).solution
    assert sol.ellipse.major_m < 10.0


def test_landmarks_on_a_north_south_line_are_noted_and_still_fix():
    lat, lon = 45.0, 30.0
    w, f = vectors(lat)
    lms = [place("north", lat, lon, 0.0, 4000.0), place("south", lat, lon, 180.0, 3000.0)]
    sol = solve_fused(w, f, COV_W, COV_F, lms).solution
    assert math.isfinite(sol.lon_rad)
    assert any("lie on one line through the vehicle at azimuth 0.0 deg" in p
               and "only the inertial latitude" in p for p in sol.problems), sol.problems
    assert sol.sigma_east_m < 2.0 and sol.sigma_north_m > 1000.0


def test_a_landmark_useless_alone_helps_the_others():
    """Alone, a bearing along the parallel gives no longitude (the paper's limit, as solve_fix);
    with another landmark it is a precise line of position across the parallel."""
    lat, lon = 48.45, 30.52
    w, f = vectors(lat)
    east = place("east-tower", lat, lon, 89.9, 30e3)
    alone = solve_fused(w, f, COV_W, COV_F, [east]).solution
    assert alone.landmark is None and any("ill-conditioned" in p for p in alone.problems)
    good = place("mast", lat, lon, -58.0, 30e3)
    ref = solve_fix(w, f, COV_W, COV_F, [east, good])
    fused = solve_fused(w, f, COV_W, COV_F, [east, good])
    assert set(fused.landmarks_used) == {"east-tower", "mast"}
    assert fused.solution.ellipse.major_m < ref.ellipse.major_m / 50


def test_a_landmark_beyond_its_range_is_left_out():
    lat, lon = 45.0, 30.0
    w, f = vectors(lat)
    lms = [place(n, lat, lon, az, 4000.0) for n, az in (("a", 0.0), ("b", 120.0), ("c", 240.0))]
    lms[2] = lms[2]._replace(max_range_m=2000.0)
    fused = solve_fused(w, f, COV_W, COV_F, lms)
    assert "c" not in fused.landmarks_used
    assert any(p.startswith("landmark 'c' left out: the fix puts it 4.0 km away")
               for p in fused.solution.problems)


def test_range_and_sigma_go_together():
    w, f = vectors(45.0)
    lm = place("m", 45.0, 30.0, 10.0, 3000.0)._replace(range_m=3000.0)
    with pytest.raises(ValueError, match="range_m and sigma_range_m go together"):
        solve_fused(w, f, COV_W, COV_F, [lm])


def _ecef(lat_deg, lon_deg, h_m):
    lat, lon = r(lat_deg), r(lon_deg)
    n = WGS84_A_M / math.sqrt(1 - WGS84_E2 * math.sin(lat) ** 2)
    return np.array([(n + h_m) * math.cos(lat) * math.cos(lon), (n + h_m) * math.cos(lat) * math.sin(lon),
                     (n * (1 - WGS84_E2) + h_m) * math.sin(lat)])


@settings(max_examples=40, deadline=None)
@given(distance=st.floats(50.0, 20e3), h1=st.floats(-100, 3000), h2=st.floats(-100, 3000),
       azimuth=st.floats(0, 360), lat=st.floats(-70, 70))
def test_slant_range_to_horizontal_distance_against_the_ecef_chord(distance, h1, h2, azimuth, lat):
    """Truth: the straight line between the two points in ECEF (a laser's path), by hand."""
    g = GEOD.Direct(lat, 0.0, azimuth, distance)
    slant = float(np.linalg.norm(_ecef(lat, 0.0, h1) - _ecef(g["lat2"], g["lon2"], h2)))
    s, ds_dr = horizontal_distance_m(slant, h1, h2, r(lat), r(azimuth))
    assert s == pytest.approx(distance, abs=1e-3)
    assert ds_dr >= 1.0 - 1e-3  # the arc on the ellipsoid is shorter than at height by h / R
    with pytest.raises(ValueError, match="must exceed the height difference"):
        horizontal_distance_m(10.0, 0.0, 50.0, 0.0)


def test_a_ranged_landmark_above_the_vehicle_uses_both_heights():
    lat, lon = 45.0, 30.0
    w, f = vectors(lat)
    g = GEOD.Direct(lat, lon, 40.0, 3000.0)
    slant = float(np.linalg.norm(_ecef(lat, lon, 150.0) - _ecef(g["lat2"], g["lon2"], 650.0)))
    lm = Landmark("hill", r(g["lat2"]), r(g["lon2"]), r(40.0 - HEADING), r(0.01), alt_m=650.0, range_m=slant,
                  sigma_range_m=1.0)
    good = solve_fused(w, f, COV_W, COV_F, [lm], vehicle_alt_m=150.0).solution
    level = solve_fused(w, f, COV_W, COV_F, [lm]).solution  # without the vehicle's: taken as level
    assert math.hypot(*error_ne(good, lat, lon)) < 0.05
    assert math.hypot(*error_ne(level, lat, lon)) == pytest.approx(slant - 3000.0, rel=0.05)  # ~41 m


def test_time_to_sigma_is_the_closed_form_without_landmarks():
    """Latitude alone: sigma_N(T)^2 = M^2 (a noise T0/T + b floor): T = T0 a / (target^2/M^2 - b)."""
    lat = 45.0
    w, f = vectors(lat)
    noise_w, floor_w = COV_W * 9.0, COV_W
    lin = solve_fused(w, f, noise_w + floor_w, COV_F, []).linearization
    floor_m = lin.horizontal_sigma_m(floor_w, COV_F)
    now_m = lin.horizontal_sigma_m(noise_w + floor_w, COV_F)
    target = 2.0 * floor_m
    t0 = 100.0
    # sigma^2 = noise_part T0/T + floor_part
    expect = t0 * (now_m**2 - floor_m**2) / (target**2 - floor_m**2) - t0
    got = rest_time_to_sigma_s(lin, noise_w, np.zeros((3, 3)), floor_w, COV_F, t0, target)
    assert got == pytest.approx(expect, rel=2e-3)
    assert rest_time_to_sigma_s(lin, noise_w, np.zeros((3, 3)), floor_w, COV_F, t0, now_m * 1.01) == 0.0
    assert rest_time_to_sigma_s(lin, noise_w, np.zeros((3, 3)), floor_w, COV_F, t0, floor_m * 0.99) is None


def test_time_to_sigma_with_a_landmark_meets_the_target_when_propagated():
    lat, lon = 49.84, 24.03
    w, f = vectors(lat)
    noise_w = COV_W * 25.0
    fused = solve_fused(w, f, noise_w + COV_W, COV_F, [place("mast", lat, lon, 20.0, 4000.0)])
    target = 2500.0
    t_more = rest_time_to_sigma_s(fused.linearization, noise_w, np.zeros((3, 3)), COV_W, COV_F, 60.0, target)
    assert t_more > 0
    k = 60.0 / (60.0 + t_more)
    after = solve_fused(w, f, noise_w * k + COV_W, COV_F, [place("mast", lat, lon, 20.0, 4000.0)])
    assert after.solution.ellipse.major_m == pytest.approx(target, rel=2e-3)


@pytest.mark.parametrize("method", ["geodesic", "rhumb", "rhumb_ellipsoid"])
def test_the_linearization_reproduces_the_fix_covariance(method):
    """time_to_valid_s propagates other input covariances through the same fix: at the fix's own
    inputs it must give the fix's own covariance (the paper's rhumb methods included)."""
    lat, lon = 48.0, 30.0
    w, f = vectors(lat)
    fused = solve_fused(w, f, COV_W, COV_F, [place("mast", lat, lon, -58.0, 30e3)], lon_method=method)
    assert fused.method == method and fused.landmarks_used == ("mast",)
    got = fused.linearization.covariance(COV_W, COV_F)
    sd = np.sqrt(np.diag(fused.solution.cov))
    np.testing.assert_allclose(got / np.outer(sd, sd), fused.solution.cov / np.outer(sd, sd), atol=1e-6)


def test_without_landmarks_longitude_is_unknown_and_nothing_is_blamed():
    w, f = vectors(45.0)
    fused = solve_fused(w, f, COV_W, COV_F, [])
    assert math.isnan(fused.solution.lon_rad) and fused.solution.problems == () and fused.landmarks_used == ()
    assert fused.solution.sigma_north_m == pytest.approx(fused.linearization.horizontal_sigma_m(COV_W, COV_F))
    # the linearization's covariance is the fix's: 5x5, the longitude's row and column unknown
    cov = fused.linearization.covariance(COV_W, COV_F)
    assert cov.shape == (5, 5) and np.isnan(cov[1]).all() and np.isnan(cov[:, 1]).all()
    keep = [0, 2, 3, 4]
    np.testing.assert_allclose(cov[np.ix_(keep, keep)], fused.solution.cov[np.ix_(keep, keep)], rtol=1e-12)


def test_a_least_squares_fix_that_does_not_converge_says_so_and_gives_no_longitude(monkeypatch):
    """Gauss-Newton cut off before it converges (one iteration from a start metres off: the
    sightings carry errors of 0.01 deg, so no start is the optimum): a reason in words and no
    longitude, never a number from an unfinished iteration."""
    import companion.nav.fusion as fusion

    lat, lon = 45.0, 30.0
    w, f = vectors(lat)
    lms = [place(n, lat, lon, az, 40e3, bearing_error_deg=e)
           for n, az, e in (("a", 10.0, 0.01), ("b", 100.0, -0.01), ("c", 200.0, 0.005))]
    monkeypatch.setattr(fusion, "MAX_ITERATIONS", 1)
    fused = solve_fused(w, f, COV_W, COV_F, lms)
    assert fused.landmarks_used == () and math.isnan(fused.solution.lon_rad)
    assert fused.solution.ellipse is None and fused.iterations == 1
    assert any("did not converge in 1 iterations" in p for p in fused.solution.problems)
    monkeypatch.undo()
    done = solve_fused(w, f, COV_W, COV_F, lms)  # the same fix given the iterations it needs
    assert done.iterations > 1 and math.hypot(*error_ne(done.solution, lat, lon)) < 20.0


def test_the_pair_of_bearing_lines_starts_the_fix_where_the_latitude_lines_cannot():
    """The inertial latitude 22 km south of the truth (a gyro bias far beyond the configured one):
    each bearing line meets that latitude beyond its landmark's 10 km range, so neither gives a
    start on its own; the two lines' intersection does, and the landmarks place the vehicle."""
    lat, lon = 45.0, 30.0
    w, f = vectors(lat - 0.2)
    lms = [place(n, lat, lon, az, 4000.0)._replace(max_range_m=10e3) for n, az in (("a", 30.0), ("b", -30.0))]
    for lm in lms:
        with pytest.raises(IllConditionedError, match="beyond its 10 km range"):
            geodesic_longitude(lm.lat_rad, lm.lon_rad, r(lat - 0.2), r(HEADING) + lm.bearing_rad,
                               lm.max_range_m)
    fused = solve_fused(w, f, COV_W, COV_F, lms)
    assert set(fused.landmarks_used) == {"a", "b"}
    assert math.hypot(*error_ne(fused.solution, lat, lon)) < 5.0


@pytest.mark.parametrize("units", [(1.0,) * 5, (1e6, 1.0, 1e-3, 1.0, 1e3)])
@pytest.mark.parametrize(("eps", "rank"), [(1.9e-12, 4), (2.1e-12, 5)])
def test_a_direction_the_observations_barely_see_is_unknown_below_the_rank_tolerance(eps, rank, units):
    """Columns c1..c4 orthonormal and a fifth c1 + eps e (e orthogonal to them): after the column
    scaling the pair (c1, c5) has singular values sqrt(1 +- 1/sqrt(1 + eps^2)), so the smallest
    over the largest is eps / 2. RANK_TOL (1e-12 of the largest) cuts at eps = 2e-12, whatever
    the units of the unknowns (columns scaled by 1e6 .. 1e-3: metres or radians)."""
    from companion.nav.fusion import _posterior

    q, _ = np.linalg.qr(np.random.default_rng(3).normal(size=(9, 5)))
    a = np.column_stack([q[:, :4], q[:, 0] + eps * q[:, 4]]) * np.array(units)
    cov, got, u, _ = _posterior(a)
    assert got == rank and u.shape == (9, rank)
    if rank == 5:  # the barely seen direction c1 - c5 has a huge but finite variance
        assert np.all(np.isfinite(cov)) and np.max(np.diag(cov) * np.square(units)) > 1e22


def test_observations_that_leave_a_direction_unknown_give_no_longitude_in_words(monkeypatch):
    import companion.nav.fusion as fusion

    lat, lon = 45.0, 30.0
    w, f = vectors(lat)
    lms = [place(n, lat, lon, az, 4000.0) for n, az in (("a", 0.0), ("b", 120.0))]
    monkeypatch.setattr(fusion, "RANK_TOL", 0.99)  # every direction but the best seen counts as unknown
    fused = solve_fused(w, f, COV_W, COV_F, lms)
    assert math.isnan(fused.solution.lon_rad) and fused.landmarks_used == ()
    assert any(p.startswith("too few observations: 2 landmark observation(s)")
               for p in fused.solution.problems)


def test_three_bearings_covariance_is_the_flat_earth_least_squares():
    """The fix's horizontal covariance, from above and from below, against the textbook
    linearization on a local plane: unknowns (north, east, heading), a bearing to a landmark at
    (d, azimuth a) has partials (sin a / d, -cos a / d, -1) and the 1-sigma of the sighting; the
    inertial latitude and heading enter as a prior with their 2x2 covariance (one gyro vector: they
    are correlated). Over 3-5 km the plane is good to far better than a percent."""
    lat, lon = 49.84, 24.03
    w, f = vectors(lat)
    geometry = (("church", 20.0, 3000.0), ("mast", 140.0, 4000.0), ("tower", 255.0, 5000.0))
    lms = [place(n, lat, lon, az, d) for n, az, d in geometry]
    sol = solve_fused(w, f, COV_W, COV_F, lms).solution
    alone = solve_fix(w, f, COV_W, COV_F)  # the inertial prior
    m, _ = radii_of_curvature_m(r(lat))
    prior = alone.cov[np.ix_([0, 2], [0, 2])] * np.outer([m, 1.0], [m, 1.0])  # (north m, heading rad)
    info = np.zeros((3, 3))
    info[np.ix_([0, 2], [0, 2])] = np.linalg.inv(prior)
    for _, az, d in geometry:
        h = np.array([math.sin(r(az)) / d, -math.cos(r(az)) / d, -1.0])
        info += np.outer(h, h) / r(0.01) ** 2
    want = np.linalg.inv(info)[:2, :2]
    got = metric_cov(sol)
    np.testing.assert_allclose(np.sqrt(np.diag(got)), np.sqrt(np.diag(want)), rtol=0.01)
    assert got[0, 1] / math.sqrt(got[0, 0] * got[1, 1]) == pytest.approx(
        want[0, 1] / math.sqrt(want[0, 0] * want[1, 1]), abs=0.01)
    assert math.sqrt(sol.cov[2, 2]) == pytest.approx(math.sqrt(np.linalg.inv(info)[2, 2]), rel=0.01)


@pytest.mark.parametrize("lat", [49.84, -62.0, 62.0])
def test_three_noisy_bearings_move_the_fix_as_the_flat_earth_least_squares_does(lat):
    """The point, not only the covariance: bearings sighted with known errors (the inertial vectors
    exact, so the prior sits on the truth) move the fix by the textbook weighted least squares,
    dx = (P^-1 + H^T H / s^2)^-1 H^T e / s^2 (north m, east m, heading rad), with the prior weighed
    by its own covariance: a prior weighed wrongly (too strong or too weak) moves it otherwise.
    Beyond 45 deg north and south too (the step's latitude is bounded by +-90 deg, no narrower)."""
    lon = 24.03
    w, f = vectors(lat)
    geometry = (("church", 20.0, 3000.0, 0.012), ("mast", 140.0, 4000.0, -0.009),
                ("tower", 255.0, 5000.0, 0.004))
    lms = [place(n, lat, lon, az, d, bearing_error_deg=e) for n, az, d, e in geometry]
    sol = solve_fused(w, f, COV_W, COV_F, lms).solution
    alone = solve_fix(w, f, COV_W, COV_F)
    assert alone.lat_rad == pytest.approx(r(lat), abs=1e-12)
    m, _ = radii_of_curvature_m(r(lat))
    prior = alone.cov[np.ix_([0, 2], [0, 2])] * np.outer([m, 1.0], [m, 1.0])
    info = np.zeros((3, 3))
    info[np.ix_([0, 2], [0, 2])] = np.linalg.inv(prior)
    rhs = np.zeros(3)
    for _, az, d, e in geometry:
        h = np.array([math.sin(r(az)) / d, -math.cos(r(az)) / d, -1.0])
        info += np.outer(h, h) / r(0.01) ** 2
        rhs += h * r(e) / r(0.01) ** 2
    want = np.linalg.solve(info, rhs)
    north, east = error_ne(sol, lat, lon)
    got = np.array([north, east, math.remainder(sol.heading_rad - r(HEADING), 2 * math.pi)])
    assert np.hypot(*want[:2]) > 0.3  # the errors move it measurably (m)
    np.testing.assert_allclose(got[:2], want[:2], rtol=0.02, atol=0.02)
    assert got[2] == pytest.approx(want[2], rel=0.02, abs=1e-7)
    # and each reported residual is z - h(x_hat) of its own landmark (geographiclib's azimuth)
    fused = solve_fused(w, f, COV_W, COV_F, lms)
    for res in fused.residuals:
        lm = next(x for x in lms if x.name == res.landmark)
        g = GEOD.Inverse(math.degrees(sol.lat_rad), math.degrees(sol.lon_rad), math.degrees(lm.lat_rad),
                         math.degrees(lm.lon_rad))
        z_minus_h = math.remainder(lm.bearing_rad - (r(g["azi1"]) - sol.heading_rad), 2 * math.pi)
        assert res.kind == "bearing" and res.residual == pytest.approx(z_minus_h, abs=1e-3 * r(0.01))


@pytest.mark.parametrize("north_deg, south_deg, collinear", [(0.2, 179.8, True), (0.4, 179.2, False)])
def test_two_bearing_lines_either_side_of_north_are_one_line_when_they_meet_within_half_a_degree(
        north_deg, south_deg, collinear):
    """Bearing lines are lines, not rays: azimuths 0.2 and 179.8 deg (taken modulo 180 deg: 0.2
    and 179.8) are lines 0.4 deg apart (180 - 179.6), one line to within the 0.5 deg cut-off;
    0.4 and 179.2 deg are 1.2 deg apart, two lines."""
    lat, lon = 45.0, 30.0
    w, f = vectors(lat)
    lms = [place("north", lat, lon, north_deg, 4000.0), place("south", lat, lon, south_deg, 3000.0)]
    sol = solve_fused(w, f, COV_W, COV_F, lms).solution
    noted = any("lie on one line through the vehicle" in p and "only the inertial latitude" in p
                for p in sol.problems)
    assert noted == collinear, sol.problems



def test_one_landmark_along_the_parallel_leaves_the_inertial_latitude_as_the_whole_linearization():
    """A lone bearing along the parallel fixes nothing (the paper's limit): the linearization the
    estimator propagates (time to valid, sigma floor) holds no observation, and its horizontal
    1-sigma is the north 1-sigma of the inertial fix without any landmark (solve_fix's)."""
    lat, lon = 48.45, 30.52
    w, f = vectors(lat)
    fused = solve_fused(w, f, COV_W, COV_F, [place("east-tower", lat, lon, 89.9, 30e3)])
    alone = solve_fix(w, f, COV_W, COV_F)
    lin = fused.linearization
    assert lin.h_obs.shape == (0, 5) and lin.sigma_obs.shape == (0,)
    assert lin.horizontal_sigma_m(COV_W, COV_F) == pytest.approx(alone.sigma_north_m, rel=1e-6)
    assert lin.horizontal_sigma_m(4 * COV_W, COV_F) == pytest.approx(2 * alone.sigma_north_m, rel=0.05)
