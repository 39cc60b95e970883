"""Segment -> Fix: honest covariance, errors within the reported sigmas, and every validity rule."""

import dataclasses
import json
import math

import numpy as np
import pytest
from geographiclib.geodesic import Geodesic
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.nav import Landmark, dcm_body_to_ned, earth_rate_ned_rad_s, specific_force_ned_m_s2
from companion.nav.constants import DEG_PER_H_TO_RAD_S, EARTH_RATE_RAD_S, STANDARD_GRAVITY_M_S2
from companion.settings import EstimateSettings, PipelineSettings
from companion.solve.estimate import (
    UNKNOWN_GYRO_BIAS_DEG_H,
    StreamFacts,
    estimate_fix,
    gyro_bias_rad_s,
    gyro_drift_rad_s,
    measurement_covariances,
    noise_density,
    sensor_verdict,
)
from companion.solve.fix import Fix
from companion.solve.segment import SegmentStats, SegmentSummary, student_inflation
from sitl_replay.grades import gm_sigma_from_bias_instability, grade
from sitl_replay.imu import simulate
from sitl_replay.scenario import Scenario

R_EARTH_M = 6.371e6
HIGHRES = StreamFacts("HIGHRES_IMU", 100.0)


def landmark(lat_deg, lon_deg, heading_deg, azimuth_deg=15.0, distance_m=20e3, sigma_deg=0.01):
    g = Geodesic.WGS84.Direct(lat_deg, lon_deg, azimuth_deg, distance_m)
    return Landmark(
        "mast",
        math.radians(g["lat2"]),
        math.radians(g["lon2"]),
        math.radians(azimuth_deg - heading_deg),
        math.radians(sigma_deg),
    )


def closed_form(
    lat_deg=45.0,
    roll_deg=1.5,
    pitch_deg=-2.0,
    heading_deg=37.0,
    *,
    omega_extra=(0, 0, 0),
    earth_rate_scale=1.0,
    var_w=1e-20,
    var_f=1e-10,
    duration_s=600.0,
    samples=60000,
):
    """A segment whose means are the exact vectors at rest (no noise in them)."""
    c_nb = dcm_body_to_ned(*(math.radians(x) for x in (roll_deg, pitch_deg, heading_deg))).T
    lat = math.radians(lat_deg)
    w = earth_rate_scale * (c_nb @ earth_rate_ned_rad_s(lat)) + np.asarray(omega_extra, float)
    f = c_nb @ specific_force_ned_m_s2(lat)
    return SegmentSummary(
        w,
        f,
        var_w * np.eye(3),
        var_f * np.eye(3),
        100.0,
        100.0 + duration_s,
        samples,
        40,
        8.0,
        "batch means",
        1.0 / samples,
    )


def configured(g) -> dict:
    """Residual biases as a datasheet would state them: turn-on bias and in-run drift together."""
    gyro = math.hypot(
        g.gyro_bias_deg_h, gm_sigma_from_bias_instability(g.gyro_bias_instability_deg_h)
    )
    accel = math.hypot(g.accel_bias_mg, gm_sigma_from_bias_instability(g.accel_bias_instability_mg))
    return dict(gyro_bias_deg_h=gyro, accel_bias_mg=accel)


def simulated_segment(g, seed, duration_s=600.0, rate=100.0, lat_deg=45.0):
    scn = Scenario(
        lat_deg=lat_deg,
        lon_deg=30.0,
        alt_m=150.0,
        heading_deg=37.0,
        roll_deg=1.5,
        pitch_deg=-2.0,
        stationary_s=duration_s,
        boot_s=2.0,
    )
    sim = simulate(scn, g, rate, seed)
    rest = sim.segment(sim.stationary_phases()[0])
    trim = int(rate)  # the pipeline's edge trim
    t, w, f = (
        sim.t_s[rest][trim:-trim],
        sim.omega_b_rad_s[rest][trim:-trim],
        sim.f_b_m_s2[rest][trim:-trim],
    )
    stats = SegmentStats(int(rate), int(2 * rate), sample_period_s=1 / rate)
    stats.add(t, w, f)
    return stats.summary(), sim.truth["stationary_segments"][0], (t, w, f)


def test_covariance_adds_residual_bias_and_truncation_to_the_data():
    s = closed_form(var_w=4e-18, var_f=1e-8)
    cfg = PipelineSettings(gyro_bias_deg_h=0.01, accel_bias_mg=0.1)
    cov_w, cov_f = measurement_covariances(
        s, cfg, StreamFacts("SCALED_IMU2", 50.0, 1e-3, 9.80665e-3)
    )
    b_g, b_a = 0.01 * DEG_PER_H_TO_RAD_S, 0.1e-3 * STANDARD_GRAVITY_M_S2
    np.testing.assert_allclose(np.diag(cov_w), 4e-18 + b_g**2 + 1e-6 / 3, rtol=1e-12)
    np.testing.assert_allclose(np.diag(cov_f), 1e-8 + b_a**2 + 9.80665e-3**2 / 3, rtol=1e-12)
    # unknown biases: consumer MEMS, never a small number
    cov_w, _ = measurement_covariances(s, PipelineSettings(), HIGHRES)
    assert math.sqrt(cov_w[0, 0]) == pytest.approx(UNKNOWN_GYRO_BIAS_DEG_H * DEG_PER_H_TO_RAD_S)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_navigation_grade_fix_is_valid_and_its_sigmas_are_honest(seed):
    g = grade("navigation")
    summary, truth, (t, _, _) = simulated_segment(g, seed)
    lm = landmark(truth["lat_deg"], truth["lon_deg"], truth["heading_deg"])
    cfg = PipelineSettings(landmarks=(lm,), alt_m=150.0, **configured(g))
    fix = estimate_fix(summary, cfg, HIGHRES)
    assert fix.valid, fix.reason
    assert fix.reason == "" and fix.sensor_verdict == "navigation grade: latitude and heading"
    # errors within 4 reported sigmas (truth from the simulator's scenario)
    for err, sigma in [
        ((fix.lat_deg - truth["lat_deg"]), fix.sigma_lat_deg),
        ((fix.lon_deg - truth["lon_deg"]), fix.sigma_lon_deg),
        (((fix.heading_deg - truth["heading_deg"] + 180) % 360 - 180), fix.sigma_heading_deg),
        ((fix.roll_deg - truth["roll_deg"]), fix.sigma_roll_deg),
        ((fix.pitch_deg - truth["pitch_deg"]), fix.sigma_pitch_deg),
    ]:
        assert abs(err) < 4 * sigma, (err, sigma)
    # docs/physics.md lower bound from the angle random walk alone, N / (Omega sqrt(T))
    n_arw = g.gyro_arw_deg_rth * math.pi / 180 / 60  # rad/sqrt(s)
    duration = t[-1] - t[0]
    bound = n_arw / (EARTH_RATE_RAD_S * math.sqrt(duration))
    assert math.radians(fix.sigma_lat_deg) > bound
    assert math.radians(fix.sigma_heading_deg) > bound / math.cos(math.radians(45.0))
    # and close to the first-order prediction (docs/physics.md "Error models" error terms):
    # var(dphi) = (b^2 + N^2 / T_eff) / Omega^2 + (a / g)^2, T_eff = 1 / (factor * rate)
    b = configured(g)["gyro_bias_deg_h"] * DEG_PER_H_TO_RAD_S
    a = configured(g)["accel_bias_mg"] * 1e-3 * STANDARD_GRAVITY_M_S2
    noise2 = n_arw**2 * 100.0 * summary.variance_factor  # white per-sample var * weights factor
    predicted = math.sqrt((b**2 + noise2) / EARTH_RATE_RAD_S**2 + (a / 9.806) ** 2)
    assert math.radians(fix.sigma_lat_deg) == pytest.approx(predicted, rel=0.15)  # not inflated either
    # heading: the east gyro error over Omega cos(lat), and the tilt's through tan(lat); the tilt
    # itself is the accelerometer's error over g (the gyro does not enter it)
    lat = math.radians(truth["lat_deg"])
    heading = math.sqrt((b**2 + noise2) / (EARTH_RATE_RAD_S * math.cos(lat)) ** 2
                        + (math.tan(lat) * a / 9.806) ** 2)
    assert math.radians(fix.sigma_heading_deg) == pytest.approx(heading, rel=0.2)
    for tilt in (fix.sigma_roll_deg, fix.sigma_pitch_deg):
        assert math.radians(tilt) == pytest.approx(a / 9.806, rel=0.05)
    assert fix.ellipse_major_m <= cfg.max_sigma_m
    assert (fix.t_start_s, fix.t_end_s, fix.samples) == (t[0], t[-1], t.shape[0])


def test_tactical_grade_finds_heading_but_not_a_usable_position():
    g = grade("tactical", gyro_bias_deg_h=0.1, gyro_bias_instability_deg_h=0.03)
    summary, truth, _ = simulated_segment(g, 4)
    lm = landmark(truth["lat_deg"], truth["lon_deg"], truth["heading_deg"])
    fix = estimate_fix(summary, PipelineSettings(landmarks=(lm,), **configured(g)), HIGHRES)
    assert fix.sigma_heading_deg < 1.0
    heading_err = (fix.heading_deg - truth["heading_deg"] + 180) % 360 - 180
    assert abs(heading_err) < 4 * fix.sigma_heading_deg
    assert fix.sigma_north_m > 20e3  # latitude: tens of km
    assert not fix.valid
    assert (
        fix.reason.startswith("horizontal 1-sigma ") and "exceeds max_sigma_m 5000 m" in fix.reason
    )
    assert fix.sensor_verdict == "tactical: heading only"


@settings(max_examples=60, deadline=None)
@given(
    lat=st.floats(-80, 80),
    roll=st.floats(-20, 20),
    pitch=st.floats(-20, 20),
    heading=st.floats(0, 359.9),
    bias=st.sampled_from([None, 15.05, 40.0, 180.0, 1800.0]),
    with_landmark=st.booleans(),
)
def test_consumer_mems_is_never_valid_even_with_perfect_data(
    lat, roll, pitch, heading, bias, with_landmark
):
    s = closed_form(lat, roll, pitch, heading)
    lms = (landmark(lat, 30.0, heading),) if with_landmark else ()
    cfg = PipelineSettings(
        gyro_bias_deg_h=bias,
        accel_bias_mg=None if bias is None else 20.0,
        landmarks=lms,
        max_sigma_m=1e7,  # the largest a config takes: 10,000 km
    )
    fix = estimate_fix(s, cfg, HIGHRES)
    assert not fix.valid
    assert fix.reason.startswith("gyro bias ") and "this IMU cannot find north" in fix.reason
    assert fix.sensor_verdict == "cannot find north"
    if bias is None:
        assert "gyro_bias_deg_h not set: assuming consumer MEMS" in fix.reason


@pytest.mark.parametrize("seed", [5, 6])
def test_consumer_mems_data_is_never_valid(seed):
    g = grade("consumer")
    summary, truth, _ = simulated_segment(g, seed, duration_s=120.0, rate=50.0)
    lm = landmark(truth["lat_deg"], truth["lon_deg"], truth["heading_deg"])
    for cfg in (
        PipelineSettings(landmarks=(lm,)),
        PipelineSettings(landmarks=(lm,), **configured(g)),
    ):
        fix = estimate_fix(summary, cfg, HIGHRES)
        assert not fix.valid and "cannot find north" in fix.reason


def test_truncated_int16_stream_is_rejected_for_its_resolution():
    g = grade("navigation")
    _, truth, (t, w, f) = simulated_segment(g, 7, duration_s=300.0, rate=50.0)
    # SCALED_IMU2 as ArduPilot sends it: mrad/s and mG, truncated toward zero
    wq, fq = np.trunc(w / 1e-3) * 1e-3, np.trunc(f / 9.80665e-3) * 9.80665e-3
    stats = SegmentStats(50, 100, sample_period_s=0.02)
    stats.add(t, wq, fq)
    lm = landmark(truth["lat_deg"], truth["lon_deg"], truth["heading_deg"])
    fix = estimate_fix(
        stats.summary(),
        PipelineSettings(landmarks=(lm,), **configured(g)),
        StreamFacts("SCALED_IMU2", 50.0, 1e-3, 9.80665e-3),
    )
    assert not fix.valid
    assert fix.reason.startswith(
        "SCALED_IMU2 gyro resolution 1 mrad/s (206 deg/h) is 14x the Earth rate: use HIGHRES_IMU"
    )
    assert fix.sensor_verdict == "cannot find north"
    assert json.loads(fix.to_json())["valid"] is False  # NaN-free JSON even without a solution


def test_earth_rate_removed_by_the_boot_calibration():
    s = closed_form(earth_rate_scale=0.02)
    cfg = PipelineSettings(
        gyro_bias_deg_h=0.003, accel_bias_mg=0.025, landmarks=(landmark(45.0, 30.0, 37.0),)
    )
    fix = estimate_fix(s, cfg, HIGHRES._replace(autopilot="ardupilot"))
    assert not fix.valid
    assert fix.reason.startswith(
        "gyro reads 0.02x the Earth rate at rest: the boot gyro calibration "
        "probably removed it (set INS_GYR_CAL=0)"
    )
    # The advice is the sending autopilot's: PX4 has no INS_GYR_CAL (docs/autopilots.md, real PX4).
    fix = estimate_fix(s, cfg, HIGHRES._replace(autopilot="px4"))
    assert not fix.valid and "EKF2_IMU_CTRL" in fix.reason and "INS_GYR_CAL" not in fix.reason
    fix = estimate_fix(s, cfg, HIGHRES)  # unknown autopilot: both cures
    assert not fix.valid and "INS_GYR_CAL=0" in fix.reason and "EKF2_IMU_CTRL" in fix.reason
    note = "INS_GYR_CAL=1 and the offsets are unknown: the Earth rate may have been removed"
    fix = estimate_fix(closed_form(), cfg, HIGHRES._replace(calibration_note=note))
    assert not fix.valid and fix.reason == note


def test_turning_or_a_bias_beyond_the_configuration_is_caught():
    s = closed_form(omega_extra=(0.0, 0.0, math.radians(0.5)))  # 0.5 deg/s: a slow steady turn
    cfg = PipelineSettings(
        gyro_bias_deg_h=0.003, accel_bias_mg=0.025, landmarks=(landmark(45.0, 30.0, 37.0),)
    )
    fix = estimate_fix(s, cfg, HIGHRES)
    assert not fix.valid
    assert (
        "x the Earth rate at rest: a bias beyond gyro_bias_deg_h 0.003, or the vehicle was "
        "turning" in fix.reason
    )


def test_each_reason_in_words_most_important_first():
    s = closed_form(duration_s=12.0, samples=24)
    fix = estimate_fix(s, PipelineSettings(), StreamFacts("RAW_IMU", 2.0, 1e-3, 9.80665e-3))
    reasons = fix.reason.split("; ")
    assert reasons[0].startswith("RAW_IMU gyro resolution")
    assert reasons[1].startswith(
        "gyro bias 180 deg/h (gyro_bias_deg_h not set: assuming consumer "
        "MEMS) is 12x the Earth rate"
    )
    assert reasons[2] == "IMU at 2 Hz is too slow (min_rate_hz 10)"
    assert reasons[3] == "rest of 12.0 s is shorter than min_rest_s 30 s"
    assert reasons[4] == "no landmark configured: longitude unknown"
    # the gyro error is 14x its reading: a first-order sigma would be meaningless, so it is unknown
    assert reasons[5] == "horizontal 1-sigma unknown: not within max_sigma_m 5000 m"
    d = json.loads(fix.to_json())
    assert d["sigma_lat_deg"] is None and d["sigma_heading_deg"] is None
    assert d["sigma_roll_deg"] is not None  # the tilt comes from the accelerometers: still known


def test_latitude_alone_bounds_the_horizontal_sigma_without_a_landmark():
    s = closed_form()  # tactical bias: latitude 1-sigma ~ R b / Omega = 106 km
    fix = estimate_fix(s, PipelineSettings(gyro_bias_deg_h=0.25, accel_bias_mg=0.5), HIGHRES)
    assert fix.sigma_north_m == pytest.approx(
        6.36e6 * 0.25 * DEG_PER_H_TO_RAD_S / EARTH_RATE_RAD_S, rel=0.02
    )
    assert fix.reason == (
        "no landmark configured: longitude unknown; horizontal 1-sigma at least "
        f"{fix.sigma_north_m / 1000:.1f} km (latitude alone) exceeds max_sigma_m 5000 m"
    )


def test_ill_conditioned_landmark_gives_no_longitude():
    s = closed_form()
    lm = landmark(45.0, 30.0, 37.0, azimuth_deg=89.8)
    fix = estimate_fix(
        s, PipelineSettings(gyro_bias_deg_h=0.003, accel_bias_mg=0.025, landmarks=(lm,)), HIGHRES
    )
    assert not fix.valid and fix.lon_deg is None
    assert "landmark 'mast'" in fix.reason and "ill-conditioned" in fix.reason


def test_fix_fields_follow_the_contract():
    s = closed_form(lat_deg=-33.9, heading_deg=359.95)
    lm = landmark(-33.9, 30.0, 359.95)
    cfg = PipelineSettings(
        gyro_bias_deg_h=0.001,
        accel_bias_mg=0.01,
        landmarks=(lm,),
        alt_m=42.0,
        estimate=EstimateSettings(lon_method="rhumb_ellipsoid"),
    )
    fix = estimate_fix(s, cfg, HIGHRES)
    assert fix.valid, fix.reason
    assert 0.0 <= fix.heading_deg < 360.0 and fix.heading_deg == pytest.approx(359.95, abs=1e-6)
    assert fix.lat_deg == pytest.approx(-33.9, abs=1e-9)
    assert fix.method == "atan2+rhumb_ellipsoid" and fix.alt_m == 42.0 and fix.landmark == "mast"
    assert (fix.t_start_s, fix.t_end_s, fix.samples, fix.imu_message) == (
        100.0,
        700.0,
        60000,
        "HIGHRES_IMU",
    )
    d = json.loads(fix.to_json())
    for key in (
        "lat_deg",
        "lon_deg",
        "alt_m",
        "heading_deg",
        "roll_deg",
        "pitch_deg",
        "sigma_lat_deg",
        "sigma_lon_deg",
        "sigma_heading_deg",
        "sigma_north_m",
        "sigma_east_m",
        "t_start_s",
        "t_end_s",
        "samples",
        "imu_message",
        "method",
        "valid",
        "reason",
    ):
        assert key in d
    assert Fix.from_dict(d) == fix


def test_degenerate_segment_gives_a_fix_record_not_a_crash():
    s = closed_form()._replace(omega_b_rad_s=np.zeros(3))
    fix = estimate_fix(s, PipelineSettings(gyro_bias_deg_h=0.003), HIGHRES)
    assert not fix.valid and "no fix: omega_b_rad_s must be non-zero" in fix.reason
    assert json.loads(fix.to_json())["lat_deg"] is None


def test_sensor_verdicts():
    def verdict(bias, lsb=0.0):
        return sensor_verdict(PipelineSettings(gyro_bias_deg_h=bias), StreamFacts("X", 100, lsb))

    assert verdict(0.003) == "navigation grade: latitude and heading"
    assert verdict(0.25) == "tactical: heading only"
    assert verdict(8.0) == verdict(None) == verdict(0.003, lsb=1e-3) == "cannot find north"


@pytest.mark.parametrize("seed", [3, 4])
def test_a_laser_range_makes_the_10_km_one_landmark_fix_metres(seed):
    """Issue 12's measurement: navigation grade at 49.84 N, one landmark 3.5 km away at azimuth 75
    deg. Alone its honest fix is ~10 km 1-sigma (the latitude error slides along the line, x tan A;
    seed 3: the latitude error puts the parallel beyond the landmark, and the fix is held on the
    ray); with a 2 m range it is a few metres, valid, and right."""
    g = grade("navigation")
    summary, truth, _ = simulated_segment(g, seed, lat_deg=49.84)
    lm = landmark(truth["lat_deg"], truth["lon_deg"], truth["heading_deg"], azimuth_deg=75.0,
                  distance_m=3500.0)
    bare = estimate_fix(summary, PipelineSettings(landmarks=(lm,), alt_m=150.0, **configured(g)), HIGHRES)
    assert not bare.valid and bare.time_to_valid_s is None
    if seed == 4:
        assert bare.ellipse_major_m == pytest.approx(10.3e3, rel=0.05)
        assert "a longer rest cannot make it valid: the residual bias alone" in bare.reason
    else:
        assert bare.lon_deg is not None and "exceeds max_sigma_m" in bare.reason
        assert "the fix is held on the ray, the side the landmark was seen from" in bare.notes
    far = Geodesic.WGS84.Inverse(truth["lat_deg"], truth["lon_deg"], bare.lat_deg, bare.lon_deg)["s12"]
    assert far < 4 * bare.ellipse_major_m
    ranged = lm._replace(alt_m=150.0, range_m=3500.0 + 1.1, sigma_range_m=2.0)
    cfg = PipelineSettings(landmarks=(ranged,), alt_m=150.0, **configured(g))
    fix = estimate_fix(summary, cfg, HIGHRES)
    assert fix.valid, fix.reason
    assert fix.ellipse_major_m < 20.0 and fix.landmarks_used == ["mast"] and fix.landmark == "mast"
    assert fix.time_to_valid_s == 0.0 and fix.alignment == "one-position" and fix.notes == ""
    g_err = Geodesic.WGS84.Inverse(truth["lat_deg"], truth["lon_deg"], fix.lat_deg, fix.lon_deg)
    assert g_err["s12"] < 4 * fix.ellipse_major_m
    # and not inflated: across the line the distance times the azimuth's 1-sigma (bearing and
    # heading), along it the range's (first order; the curvature term adds millimetres here)
    sigma_az = math.hypot(lm.sigma_bearing_rad, math.radians(bare.sigma_heading_deg))
    expected = math.hypot(3500.0 * sigma_az, 2.0)
    assert math.hypot(fix.ellipse_major_m, fix.ellipse_minor_m) == pytest.approx(expected, rel=0.1)


def test_time_to_valid_predicts_the_rest_that_meets_max_sigma():
    """From 60 s of navigation-grade data: how much longer. A second, independent rest of that total
    length then gives a horizontal 1-sigma at max_sigma_m (within the scatter of a 60 s noise
    estimate)."""
    g = grade("navigation")
    summary, truth, _ = simulated_segment(g, 5, duration_s=60.0)
    cfg = PipelineSettings(landmarks=(landmark(truth["lat_deg"], truth["lon_deg"], truth["heading_deg"]),),
                           alt_m=150.0, max_sigma_m=2500.0, **configured(g))
    fix = estimate_fix(summary, cfg, HIGHRES)
    assert not fix.valid and fix.reason.startswith("horizontal 1-sigma")
    assert 200.0 < fix.time_to_valid_s < 3000.0
    later, _, _ = simulated_segment(g, 6, duration_s=summary.duration_s + fix.time_to_valid_s + 2.0)
    after = estimate_fix(later, cfg, HIGHRES)
    assert after.ellipse_major_m == pytest.approx(2500.0, rel=0.15)
    # a rest still short of min_rest_s waits at least for that
    short = estimate_fix(summary, dataclasses.replace(cfg, max_sigma_m=1e5,
                                                      estimate=EstimateSettings(min_rest_s=100.0)), HIGHRES)
    assert short.time_to_valid_s == pytest.approx(100.0 - summary.duration_s)
    # a sensor fault no rest can cure: null
    bad = estimate_fix(summary, dataclasses.replace(cfg, landmarks=()), HIGHRES)
    assert bad.time_to_valid_s is None and "no landmark configured" in bad.reason


def test_several_landmarks_fuse_and_a_wrong_one_is_named_in_the_notes():
    s = closed_form(lat_deg=45.0)
    lms = [landmark(45.0, 30.0, 37.0, azimuth_deg=az, distance_m=4000.0)._replace(name=n)
           for n, az in (("a", 10.0), ("b", 80.0), ("c", 160.0), ("d", 230.0), ("e", 300.0))]
    lms[3] = lms[3]._replace(bearing_rad=lms[3].bearing_rad + math.radians(0.4))
    cfg = PipelineSettings(gyro_bias_deg_h=0.003, accel_bias_mg=0.025, landmarks=tuple(lms), alt_m=100.0)
    fix = estimate_fix(s, cfg, HIGHRES)
    assert fix.valid, fix.reason
    assert sorted(fix.landmarks_used) == ["a", "b", "c", "e"] and fix.landmark == fix.landmarks_used[0]
    assert fix.notes.startswith("landmark 'd' left out: its bearing disagrees with the rest by")
    assert fix.ellipse_major_m < 2.0 and fix.method == "atan2+geodesic"
    assert fix.lat_deg == pytest.approx(45.0, abs=1e-6) and fix.lon_deg == pytest.approx(30.0, abs=1e-6)


def test_the_new_fix_keys_survive_json_and_the_state_file_check():
    from companion.service.statefile import check_fix_fields

    s = closed_form(lat_deg=45.0)
    lm = landmark(45.0, 30.0, 37.0)._replace(range_m=20e3, sigma_range_m=2.0)
    fix = estimate_fix(s, PipelineSettings(gyro_bias_deg_h=0.003, accel_bias_mg=0.025, landmarks=(lm,),
                                           alt_m=100.0), HIGHRES)
    d = json.loads(fix.to_json())
    assert d["landmarks_used"] == ["mast"] and d["alignment"] == "one-position"
    assert d["time_to_valid_s"] == 0.0 and d["notes"] == ""
    check_fix_fields(d)
    assert Fix.from_dict(d) == fix
    never = dataclasses.replace(fix, time_to_valid_s=None, valid=True)
    check_fix_fields(json.loads(never.to_json()))  # null: never
    old = {k: v for k, v in d.items() if k not in ("landmarks_used", "alignment", "time_to_valid_s", "notes")}
    check_fix_fields(old)  # a state file written before these keys still restores
    assert Fix.from_dict(old).landmarks_used is None
    with pytest.raises(ValueError, match="landmarks_used must be a list of names"):
        Fix.from_dict({**d, "landmarks_used": [1]})


OMEGA_DEG_H = EARTH_RATE_RAD_S / DEG_PER_H_TO_RAD_S  # 15.04 deg/h


@pytest.mark.parametrize(("ratio", "no_north"), [(0.0995, False), (0.1005, True)])
def test_no_north_below_a_tenth_of_the_earth_rate(ratio, no_north):
    """A gyro error of 0.1 Omega turns the gyrocompass' heading by atan(0.1) = 5.7 deg even at the
    equator: from there on the IMU 'cannot find north', whether the error is the configured bias
    or the stream's resolution (an LSB's uniform truncation, LSB / sqrt 3)."""
    s = closed_form()
    cfg = PipelineSettings(gyro_bias_deg_h=ratio * OMEGA_DEG_H, accel_bias_mg=0.025,
                           landmarks=(landmark(45.0, 30.0, 37.0),))
    fix = estimate_fix(s, cfg, HIGHRES)
    assert (fix.sensor_verdict == "cannot find north") is no_north
    assert ("this IMU cannot find north" in fix.reason) is no_north
    lsb = StreamFacts("X", 100.0, math.sqrt(3.0) * ratio * EARTH_RATE_RAD_S)
    assert (sensor_verdict(PipelineSettings(gyro_bias_deg_h=0.003), lsb) == "cannot find north") is no_north


@pytest.mark.parametrize(("ratio", "grade_words"), [(0.99, "navigation grade: latitude and heading"),
                                                    (1.01, "tactical: heading only")])
def test_navigation_grade_when_the_bias_alone_keeps_latitude_within_max_sigma(ratio, grade_words):
    """The latitude error of a gyro bias b is b / Omega rad (a R b / Omega metres on the Earth):
    navigation grade while that is within max_sigma_m."""
    from companion.nav.constants import WGS84_A_M

    bias_deg_h = ratio * 5000.0 / WGS84_A_M * OMEGA_DEG_H
    assert sensor_verdict(PipelineSettings(gyro_bias_deg_h=bias_deg_h), HIGHRES) == grade_words


def _noisy(scale, sigma_ratio, duration_s=600.0):
    """The exact rest with the gyro read scale x Omega in magnitude and a data (batch-means)
    1-sigma of sigma_ratio x Omega per axis."""
    return closed_form(earth_rate_scale=scale, var_w=(sigma_ratio * EARTH_RATE_RAD_S) ** 2,
                       duration_s=duration_s)


@pytest.mark.parametrize("scale", [1.05, 0.97])  # the gyro reads more, or less, than Omega
@pytest.mark.parametrize(("margin", "unknown"), [(0.98, False), (1.02, True)])
def test_latitude_and_heading_unknown_beyond_three_tenths_of_the_smaller_of_reading_and_omega(
        scale, margin, unknown):
    """LINEAR_LIMIT: the first-order sigmas hold while the gyro's 1-sigma is below 0.3 of the
    signal, the smaller of |gyro| and Omega (a reading above Omega is bias, not more signal)."""
    limit = 0.3 * min(scale, 1.0)
    cfg = PipelineSettings(gyro_bias_deg_h=1e-4, accel_bias_mg=0.025, max_sigma_m=1e7,
                           landmarks=(landmark(45.0, 30.0, 37.0),))
    fix = estimate_fix(_noisy(scale, margin * limit), cfg, HIGHRES)
    sigmas = (fix.sigma_lat_deg, fix.sigma_heading_deg, fix.sigma_north_m, fix.ellipse_major_m)
    if unknown:
        assert all(s == math.inf for s in sigmas) and fix.corr_north_east is None
        assert "Earth-rate signal: latitude and heading unknown" in fix.reason
    else:
        assert all(math.isfinite(s) for s in sigmas)
        assert "unknown" not in fix.reason


@pytest.mark.parametrize("scale", [1.05, 0.97])
def test_time_to_valid_waits_for_the_gyro_noise_to_fall_below_the_linear_limit(scale):
    """Only the batch-means part falls with the rest's length T: sigma^2(T) = s^2 D / T + b^2.
    The first-order sigmas return when that is below (0.3 min(|gyro|, Omega))^2, so the rest must
    last T = D s^2 / ((0.3 min)^2 - b^2) (max_sigma_m large: nothing else binds)."""
    duration = 600.0
    s_ratio, b = 0.4, 1e-4 * DEG_PER_H_TO_RAD_S
    cfg = PipelineSettings(gyro_bias_deg_h=1e-4, accel_bias_mg=0.025, max_sigma_m=1e7,
                           landmarks=(landmark(45.0, 30.0, 37.0),))
    fix = estimate_fix(_noisy(scale, s_ratio, duration), cfg, HIGHRES)
    assert not fix.valid and "latitude and heading unknown" in fix.reason
    limit = 0.3 * min(scale, 1.0) * EARTH_RATE_RAD_S
    total = duration * (s_ratio * EARTH_RATE_RAD_S) ** 2 / (limit**2 - b**2)
    assert fix.time_to_valid_s == pytest.approx(total - duration, rel=3e-3)
    later = estimate_fix(_noisy(scale, s_ratio * math.sqrt(duration / (total * 1.01)), total * 1.01), cfg,
                         HIGHRES)
    assert later.valid and later.time_to_valid_s == 0.0


def test_a_least_squares_fix_that_does_not_converge_is_an_invalid_fix_with_its_reason(monkeypatch):
    import companion.nav.fusion as fusion

    monkeypatch.setattr(fusion, "MAX_ITERATIONS", 1)
    lms = tuple(landmark(45.0, 30.0, 37.0, azimuth_deg=az, distance_m=40e3)._replace(
        name=n, bearing_rad=landmark(45.0, 30.0, 37.0, azimuth_deg=az, distance_m=40e3).bearing_rad + e)
        for n, az, e in (("a", 10.0, 2e-4), ("b", 100.0, -2e-4), ("c", 200.0, 1e-4)))
    fix = estimate_fix(closed_form(), PipelineSettings(gyro_bias_deg_h=0.003, accel_bias_mg=0.025,
                                                       landmarks=lms), HIGHRES)
    assert not fix.valid and "the least-squares fix did not converge in 1 iterations" in fix.reason
    assert fix.lon_deg is None and fix.landmarks_used == [] and fix.time_to_valid_s is None
    assert json.loads(fix.to_json())["valid"] is False


@pytest.mark.parametrize(("scale", "words"), [
    (1.0198, None), (1.0202, "or the vehicle was turning"),
    (0.9802, None), (0.9798, "a bias or scale error beyond gyro_bias_deg_h"),
    (0.51, "a bias or scale error beyond gyro_bias_deg_h"), (0.49, "x the Earth rate at rest: "),
])
def test_the_gyro_must_read_the_earth_rate_within_2_percent_plus_5_sigma(scale, words):
    """|mean gyro| against Omega: within 5 of its 1-sigma plus 2 % (scale errors) it is the Earth
    rate; beyond, a bias or a turn; below half of it, the boot calibration took it away. (The
    1-sigma here is 1e-10 of Omega: the 2 % alone.)"""
    cfg = PipelineSettings(gyro_bias_deg_h=1e-6, accel_bias_mg=0.025, landmarks=(landmark(45.0, 30.0, 37.0),))
    segment = closed_form(earth_rate_scale=scale, var_w=(1e-10 * EARTH_RATE_RAD_S) ** 2)
    fix = estimate_fix(segment, cfg, HIGHRES)
    said = [r for r in fix.reason.split("; ") if "x the Earth rate at rest" in r]
    if words is None:
        assert said == []
    else:
        assert len(said) == 1 and words in said[0]
        calibrated_away = scale < 0.5
        assert ("a bias or scale error" in said[0]) is (not calibrated_away and scale < 1)


@pytest.mark.parametrize(("short_by_s", "too_short"), [(5e-7, False), (2e-6, True)])
def test_a_rest_lasts_min_rest_s_within_a_microsecond(short_by_s, too_short):
    """DURATION_TOLERANCE_S: the IMU clock's tick can put the first fix's t - t_first a hair below
    min_rest_s (30 s here); within 1e-6 s it counts as the full rest."""
    fix = estimate_fix(closed_form(duration_s=30.0 - short_by_s), PipelineSettings(gyro_bias_deg_h=0.003),
                       HIGHRES)
    assert ("shorter than min_rest_s 30 s" in fix.reason) is too_short


def test_the_drift_between_rests_is_the_gauss_markov_sigma_whose_allan_peak_is_0_664_b():
    """gyro_drift_rad_s: the stationary sigma of the Gauss-Markov bias whose Allan deviation
    peaks at 0.664 B (IEEE Std 952's flicker floor, B in deg/h). The truth here is the Allan
    variance computed from the process's autocorrelation R(u) = sigma^2 exp(-|u|/T) alone:
    D(t) = E[(X(t) - X(0))^2] = 2 int_0^t (t - u) R(u) du for the integrated rate X, and
    AVAR(tau) = (4 D(tau) - D(2 tau)) / (2 tau^2), integrated numerically (no closed form used)."""
    b_deg_h, t_corr_s = 0.05, 100.0
    sigma = gyro_drift_rad_s(PipelineSettings(gyro_bias_instability_deg_h=b_deg_h))

    def structure(t_s: np.ndarray) -> np.ndarray:
        u = np.linspace(0.0, 1.0, 4001)[None, :] * t_s[:, None]
        integrand = (t_s[:, None] - u) * sigma**2 * np.exp(-u / t_corr_s)
        return 2.0 * np.trapezoid(integrand, u, axis=1)

    tau_s = np.linspace(0.5, 5.0, 901) * t_corr_s
    adev = np.sqrt((4.0 * structure(tau_s) - structure(2.0 * tau_s)) / (2.0 * tau_s**2))
    b_rad_s = math.radians(b_deg_h) / 3600.0
    assert adev.max() == pytest.approx(0.664 * b_rad_s, rel=1e-3)
    assert tau_s[np.argmax(adev)] == pytest.approx(1.89 * t_corr_s, rel=0.01)
    # no instability configured: the drift is as large as the whole residual bias
    unset = PipelineSettings(gyro_bias_deg_h=0.2)
    assert gyro_drift_rad_s(unset) == gyro_bias_rad_s(unset) == pytest.approx(math.radians(0.2) / 3600.0)


def test_a_carried_sightings_variance_takes_its_share_of_max_sigma_in_quadrature():
    """A sighting carried with a displacement 1-sigma of 1500 m (which no rest shrinks) leaves
    sqrt(2500^2 - 1500^2) = 2000 m of a 2500 m max_sigma_m to the rest: the time to valid is
    the one for max_sigma_m = 2000 m without it; a carried 1-sigma of max_sigma_m or more never
    gets there."""
    from companion.solve.carry import HeldSighting

    g = grade("navigation")
    summary, truth, _ = simulated_segment(g, 5, duration_s=60.0)
    lm = landmark(truth["lat_deg"], truth["lon_deg"], truth["heading_deg"])
    cfg = PipelineSettings(landmarks=(lm,), alt_m=150.0, max_sigma_m=2500.0, **configured(g))
    reference = estimate_fix(summary, dataclasses.replace(cfg, max_sigma_m=2000.0), HIGHRES)
    assert reference.time_to_valid_s is not None and reference.time_to_valid_s > 100.0

    def carried(sigma_m):
        held = HeldSighting(lm, cov_d_m2=sigma_m**2 * np.eye(2), hops=1)
        return estimate_fix(summary, cfg, HIGHRES, carried={lm.name: held})

    assert carried(1500.0).time_to_valid_s == pytest.approx(reference.time_to_valid_s, rel=1e-6)
    assert carried(2500.0).time_to_valid_s is None


def test_no_north_from_exactly_a_tenth_of_the_earth_rate_on():
    """The line is drawn at 0.1 Omega itself: a configured bias of exactly a tenth (to the bit)
    cannot find north, the float just below it can."""
    at = 0.1 * EARTH_RATE_RAD_S / DEG_PER_H_TO_RAD_S
    assert at * DEG_PER_H_TO_RAD_S == 0.1 * EARTH_RATE_RAD_S  # exactly on the line
    for b_deg_h, no_north in ((at, True), (math.nextafter(at, 0.0), False)):
        cfg = PipelineSettings(gyro_bias_deg_h=b_deg_h, accel_bias_mg=0.025,
                               landmarks=(landmark(45.0, 30.0, 37.0),))
        fix = estimate_fix(closed_form(), cfg, HIGHRES)
        assert (fix.sensor_verdict == "cannot find north") is no_north
        assert ("this IMU cannot find north" in fix.reason) is no_north


@pytest.mark.parametrize("rate_hz, seconds", [(100.0, 200.0), (50.0, 60.0)])
def test_noise_density_is_the_white_noise_psd_the_rest_measured(rate_hz, seconds):
    """White gyro noise of per-sample sigma s at rate r has the density q = s^2 / r (IEEE Std
    952's angle random walk squared): what a rotation integrated over dt gains, q dt per axis. The
    rest's tapered mean and batch-means covariance give it back, less the Student inflation the
    covariance carries, within 3 of its sampling errors (a variance from K block means: a
    relative sd of sqrt(2 / (K - 1)), averaged over three axes)."""
    rng = np.random.default_rng(int(rate_hz))
    n, s = int(rate_hz * seconds), 2e-5
    t = np.arange(n) / rate_hz
    w = rng.normal(0.0, s, (n, 3))
    f = np.tile([0.0, 0.0, -9.81], (n, 1)) + rng.normal(0.0, 1e-3, (n, 3))
    stats = SegmentStats(int(rate_hz), int(2 * rate_hz), sample_period_s=1 / rate_hz)
    stats.add(t, w, f)
    summary = stats.summary()
    k = summary.blocks
    assert noise_density(summary) / student_inflation(k - 1) == pytest.approx(
        s**2 / rate_hz, rel=3.0 * math.sqrt(2.0 / (k - 1) / 3.0))
