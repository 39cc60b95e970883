"""companion.nav.strapdown against the simulator's exact kinematics (sitl_replay.scenario): a taxi
of 30 s with a 120 deg turn between two rests, sensor errors drawn from their configured sigmas."""

import math

import numpy as np
import pytest

from companion.nav.constants import DEG_PER_H_TO_RAD_S, radii_of_curvature_m
from companion.nav.strapdown import ZUPT_CHI2_LIMIT, ImuErrors, RestAttitude, integrate_motion
from sitl_replay.scenario import Scenario, trajectory

RATE_HZ = 200.0


@pytest.fixture(scope="module")
def taxi():
    scn = Scenario(lat_deg=50.45, lon_deg=30.52, alt_m=150.0, heading_deg=311.0, roll_deg=1.5, pitch_deg=-2.0,
                   stationary_s=60.0, boot_s=20.0, taxi_s=30.0, taxi_speed_m_s=4.0, taxi_turn_deg=120.0)
    tr = trajectory(scn, RATE_HZ)
    phases = {p.kind: p for p in tr.phases}
    i0 = phases["boot"].end_index - int(RATE_HZ)  # the last second of the first rest
    i1 = phases["stationary"].start_index + int(RATE_HZ)  # into the second
    m, n = radii_of_curvature_m(tr.lat_rad[i0])
    d_ne = np.array([(tr.lat_rad[i1] - tr.lat_rad[i0]) * m,
                     (tr.lon_rad[i1] - tr.lon_rad[i0]) * n * math.cos(tr.lat_rad[i0])])
    turn = math.remainder(tr.yaw_rad[i1] - tr.yaw_rad[i0], 2 * math.pi)
    return tr, i0, i1, d_ne, turn


def _run(taxi, rng, gyro_deg_h, accel_mg, sigma_heading_deg, scale_ppm=0.0, keep=None):
    tr, i0, i1, _, _ = taxi
    b_g = rng.normal(0.0, gyro_deg_h * DEG_PER_H_TO_RAD_S, 3)
    b_a = rng.normal(0.0, accel_mg * 9.80665e-3, 3)
    k_g = 1.0 + rng.normal(0.0, scale_ppm * 1e-6)
    sl = slice(i0, i1) if keep is None else keep
    w = tr.omega_ib_b_rad_s[sl] * k_g + b_g
    f = tr.f_b_m_s2[sl] + b_a
    f_rest = tr.f_b_m_s2[i0] + b_a  # the first rest levels itself on what its accelerometers read
    roll = math.atan2(-f_rest[1], -f_rest[2])
    pitch = math.atan2(f_rest[0], math.hypot(f_rest[1], f_rest[2]))
    heading = tr.yaw_rad[i0] + math.radians(rng.normal(0.0, sigma_heading_deg))
    start = RestAttitude(tr.lat_rad[i0], roll, pitch, heading, math.radians(sigma_heading_deg),
                         float(np.linalg.norm(f_rest)))
    errors = ImuErrors(gyro_deg_h * DEG_PER_H_TO_RAD_S, accel_mg * 9.80665e-3, scale_ppm * 1e-6,
                       scale_ppm * 1e-6, 1e-14, 1e-12)
    return integrate_motion(tr.t_s[sl], w, f, start, errors)


def test_exact_sensors_give_the_taxi_to_millimetres(taxi):
    _, _, _, d_ne, turn = taxi
    motion = _run(taxi, np.random.default_rng(0), 0.0, 0.0, 0.0)
    assert np.hypot(*d_ne) > 50.0  # a real drive, not a turn in place
    np.testing.assert_allclose(motion.displacement_ne_m, d_ne, atol=5e-3)
    assert motion.turn_rad == pytest.approx(turn, abs=math.radians(1e-4))
    assert motion.followed and np.linalg.norm(motion.velocity_end_ned_m_s) < 1e-3
    assert motion.duration_s == pytest.approx(32.0, abs=0.01)


@pytest.mark.parametrize(("gyro_deg_h", "accel_mg", "sigma_heading_deg", "scale_ppm"),
                         [(1.0, 1.0, 0.5, 300.0), (0.003, 0.025, 0.05, 5.0)])
def test_the_covariance_holds_over_drawn_sensor_errors(taxi, gyro_deg_h, accel_mg, sigma_heading_deg,
                                                       scale_ppm):
    """Tactical and navigation grade: the truth's Mahalanobis distance from the displacement has the
    chi-square(2) distribution's mean 2 or less (never far above), none beyond the 0.1 % level; the
    turn's error within its sigma on the same terms."""
    _, _, _, d_ne, turn = taxi
    rng = np.random.default_rng(42)
    d2, z_turn = [], []
    for _ in range(150):
        motion = _run(taxi, rng, gyro_deg_h, accel_mg, sigma_heading_deg, scale_ppm)
        e = motion.displacement_ne_m - d_ne
        d2.append(float(e @ np.linalg.solve(motion.cov_displacement_m2, e)))
        z_turn.append((motion.turn_rad - turn) / motion.sigma_turn_rad)
        assert motion.followed
    assert max(d2) < 13.8 and 0.4 < np.mean(d2) < 2.6, (max(d2), np.mean(d2))
    assert max(np.abs(z_turn)) < 3.9 and np.sqrt(np.mean(np.square(z_turn))) < 1.25


def test_a_motion_the_sensors_misread_is_seen_at_the_next_rest(taxi):
    """Half a second of the taxi read as zeros (a driver's dropout): the integration ends at the
    second rest with a velocity its covariance cannot explain, so the motion counts as not followed."""
    tr, i0, i1, _, _ = taxi
    mid = (i0 + i1) // 2
    saved = tr.f_b_m_s2[mid:mid + int(RATE_HZ / 2)].copy()
    tr.f_b_m_s2[mid:mid + int(RATE_HZ / 2)] = 0.0
    try:
        motion = _run(taxi, np.random.default_rng(1), 0.003, 0.025, 0.05)
    finally:
        tr.f_b_m_s2[mid:mid + int(RATE_HZ / 2)] = saved
    assert not motion.followed and motion.zupt_chi2 > 100 * ZUPT_CHI2_LIMIT


def test_bad_samples_are_refused_in_words():
    start = RestAttitude(0.8, 0.0, 0.0, 0.0, 0.01, 9.81)
    errors = ImuErrors(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    t = np.array([0.0, 0.01, 0.01])
    with pytest.raises(ValueError, match="increasing"):
        integrate_motion(t, np.zeros((3, 3)), np.tile([0.0, 0.0, -9.81], (3, 1)), start, errors)
    with pytest.raises(ValueError, match="n >= 2"):
        integrate_motion(t[:1], np.zeros((1, 3)), np.zeros((1, 3)), start, errors)


def test_filled_samples_widen_the_turn_by_what_they_missed(taxi):
    """Angular vibration (the rate of a white wobble angle: 0.3 deg/s rms at 200 Hz, no drift of
    its own, so none of it is in the sensor's noise density) and 11 % of the samples lost at
    random, each filled by linear interpolation from the nearest real ones (what no model beats
    on such vibration). The turn's error over 120 draws, in its own sigma: honest when the fills
    are named (rms within 0.5-1.25, none beyond 4); taken as data, the fills' errors (dt x the
    vibration each, which no longer cancels) make the same draws' rms above 3."""
    tr, i0, i1, _, turn = taxi
    rng = np.random.default_rng(7)
    dt = 1.0 / RATE_HZ
    sd_angle_rad = math.radians(0.3) * dt / math.sqrt(2.0)  # rate = d(angle)/dt: sd 0.3 deg/s
    errors = ImuErrors(0.0, 0.0, 0.0, 0.0, 1e-16, 1e-12)
    f_rest = tr.f_b_m_s2[i0]
    start = RestAttitude(tr.lat_rad[i0], math.atan2(-f_rest[1], -f_rest[2]),
                         math.atan2(f_rest[0], math.hypot(f_rest[1], f_rest[2])), tr.yaw_rad[i0],
                         math.radians(0.01), float(np.linalg.norm(f_rest)))
    t = tr.t_s[i0:i1]
    f = tr.f_b_m_s2[i0:i1]
    z_named, z_data = [], []
    for _ in range(120):
        wobble = rng.normal(0.0, sd_angle_rad, (t.shape[0] + 1, 3))
        w = tr.omega_ib_b_rad_s[i0:i1] + np.diff(wobble, axis=0) / dt
        real = rng.random(t.shape[0]) >= 0.11
        real[[0, 1, -2, -1]] = True
        filled = w.copy()
        lost = np.flatnonzero(~real)
        for k in range(3):
            filled[lost, k] = np.interp(t[lost], t[real], w[real, k])
        named = integrate_motion(t, filled, f, start, errors, real)
        data = integrate_motion(t, filled, f, start, errors)
        z_named.append((named.turn_rad - turn) / named.sigma_turn_rad)
        z_data.append((data.turn_rad - turn) / data.sigma_turn_rad)
    rms = lambda z: float(np.sqrt(np.mean(np.square(z))))  # noqa: E731
    assert 0.5 <= rms(z_named) <= 1.25 and max(np.abs(z_named)) < 4.0, (rms(z_named), max(np.abs(z_named)))
    assert rms(z_data) > 3.0, rms(z_data)


def test_a_motion_with_too_few_samples_in_a_row_is_refused_in_words(taxi):
    tr, i0, i1, _, _ = taxi
    real = np.zeros(i1 - i0, bool)
    real[::2] = True  # every other sample lost: no three in a row to measure what was missed
    f_rest = tr.f_b_m_s2[i0]
    start = RestAttitude(tr.lat_rad[i0], 0.0, 0.0, tr.yaw_rad[i0], 0.01, float(np.linalg.norm(f_rest)))
    with pytest.raises(ValueError, match="too few samples arrived"):
        integrate_motion(tr.t_s[i0:i1], tr.omega_ib_b_rad_s[i0:i1], tr.f_b_m_s2[i0:i1], start,
                         ImuErrors(0.0, 0.0, 0.0, 0.0, 1e-14, 1e-12), real)
