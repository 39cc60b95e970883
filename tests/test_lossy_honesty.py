"""Lost samples leave the fixes honest: judged against the simulated truth, not the intact fix alone.

A navigation-grade rest at 200 Hz (sitl_replay's physics) with engine tones at 37, 39, 41 and 43 Hz
whose amplitudes wander (added here, sample by sample), a landmark 4.2 km away sighted with a laser
range, and samples lost at random or in Gilbert-Elliott bursts before they reach the pipeline (a
lost HIGHRES_IMU frame is a lost sample). Errors are measured against the truth in the fix's own
sigmas: heading and latitude each in theirs, the position along and across its ellipse
(Mahalanobis distance with the fix's north/east covariance).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from geographiclib.geodesic import Geodesic

from companion.nav import Landmark
from companion.pipeline import FixUpdate, ImuBatch, Pipeline, SegmentEnded
from companion.settings import EstimateSettings, PipelineSettings
from companion.solve.segment import PiecewiseStats, SegmentStats, student_inflation
from companion.stream.gapfill import GapFiller
from sitl_replay.degrade import GilbertElliott
from sitl_replay.grades import grade
from sitl_replay.imu import simulate
from sitl_replay.scenario import Scenario

RATE_HZ = 200.0
GEOD = Geodesic.WGS84
DEG = math.pi / 180.0


def tones(t_s: np.ndarray, seed: int, on: bool = True) -> np.ndarray:
    """(n, 6) engine vibration: four tones, gyro 0.15 deg/s and accel 0.25-0.5 m/s^2 each, their
    amplitudes wandering +-40 % with periods of 10-100 s."""
    out = np.zeros((t_s.shape[0], 6))
    if not on:
        return out
    rng = np.random.default_rng(1000 + seed)
    amp = np.array([0.15 * DEG, 0.15 * DEG, 0.05 * DEG, 0.25, 0.25, 0.5])
    for hz in (37.0, 39.0, 41.0, 43.0):
        phase = rng.uniform(0.0, 2.0 * math.pi, 6)
        wander_hz, wander_phase = rng.uniform(0.01, 0.1), rng.uniform(0.0, 2.0 * math.pi)
        env = 1.0 + 0.4 * np.sin(2.0 * math.pi * wander_hz * t_s + wander_phase)
        out += amp * env[:, None] * np.sin(2.0 * math.pi * hz * t_s[:, None] + phase)
    return out


def rest(seed: int, rest_s: float, vibration: bool = True):
    """(t, omega, f, truth (lat, lon, heading deg), a ranged landmark) of one simulated rest."""
    scn = Scenario(lat_deg=50.4501, lon_deg=30.5234, alt_m=150.0, heading_deg=290.0, roll_deg=1.0,
                   pitch_deg=-1.5, stationary_s=rest_s, taxi_s=5.0, drive_off_s=5.0, boot_s=2.0)
    sim = simulate(scn, grade("navigation"), RATE_HZ, seed)
    t = np.asarray(sim.t_s, dtype=np.float64)
    v = tones(t, seed, vibration)
    phase = next(p for p in sim.phases if p.kind == "stationary")
    i = phase.start_index - sim.log_start_index + 10
    truth = (math.degrees(sim.lat_rad[i]), math.degrees(sim.lon_rad[i]), math.degrees(sim.yaw_rad[i]))
    far = GEOD.Direct(truth[0], truth[1], 311.0, 4200.0)
    mast = Landmark("mast", math.radians(far["lat2"]), math.radians(far["lon2"]),
                    math.radians((311.0 - truth[2]) % 360.0), math.radians(0.01), alt_m=150.0,
                    range_m=4200.0, sigma_range_m=1.0)
    return t, sim.omega_b_rad_s + v[:, :3], sim.f_b_m_s2 + v[:, 3:], truth, mast


def settings(landmarks=(), interval_s: float = math.inf) -> PipelineSettings:
    return PipelineSettings(gyro_bias_deg_h=0.0034, accel_bias_mg=0.026, landmarks=tuple(landmarks),
                            alt_m=150.0, estimate=EstimateSettings(update_interval_s=interval_s))


def kept(n: int, kind: str, fraction: float, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    if kind == "random":
        return rng.random(n) >= fraction
    link = GilbertElliott(fraction, 20, rng)
    return np.array([not link.lost(u) for u in rng.random(n)])


def replay(st: PipelineSettings, t, w, f, keep) -> list:
    p = Pipeline(st)
    t, w, f = t[keep], w[keep], f[keep]
    events = []
    for a in range(0, t.shape[0], 4000):
        events += p.feed(ImuBatch(t[a:a + 4000], w[a:a + 4000], f[a:a + 4000], message="HIGHRES_IMU"))
    return events + p.finish()


def main_fix(events):
    finals = [e.fix for e in events if isinstance(e, FixUpdate) and e.final]
    return max(finals, key=lambda x: x.t_end_s - x.t_start_s)


def own_sigmas(fix, truth) -> float:
    """The largest of |heading error|, |latitude error| and the horizontal Mahalanobis distance,
    each in the fix's own sigmas."""
    lat, lon, heading = truth
    d_heading = (fix.heading_deg - heading + 180.0) % 360.0 - 180.0
    worst = max(abs(d_heading) / fix.sigma_heading_deg, abs(fix.lat_deg - lat) / fix.sigma_lat_deg)
    inv = GEOD.Inverse(lat, lon, fix.lat_deg, fix.lon_deg)
    az = math.radians(inv["azi1"])
    d = inv["s12"] * np.array([math.cos(az), math.sin(az)])
    sn, se, c = fix.sigma_north_m, fix.sigma_east_m, fix.corr_north_east or 0.0
    cov = np.array([[sn * sn, c * sn * se], [c * sn * se, se * se]])
    return max(worst, math.sqrt(float(d @ np.linalg.solve(cov, d))))


@pytest.mark.parametrize("seed", [1, 2, 6, 7])
def test_every_interim_fix_on_a_lossy_link_lies_within_4_of_its_sigmas(seed):
    """The first fixes of a rest (from 30 s on, every 2 s) through 5 % and 20 % random loss. (Seed 6
    at 20 %: the run rate came out 100 Hz, and the rest broke into a dozen without a fix.)"""
    t, w, f, truth, mast = rest(seed, 50.0)
    for fraction in (0.05, 0.20):
        events = replay(settings([mast], 2.0), t, w, f, kept(t.shape[0], "random", fraction, 100 + seed))
        fixes = [e.fix for e in events if isinstance(e, FixUpdate) and e.fix.valid]
        assert len(fixes) >= 5, (fraction, len(fixes))
        worst = max(own_sigmas(x, truth) for x in fixes)
        assert worst <= 4.0, (fraction, worst)


def test_a_quiet_rest_through_bursty_loss_stays_one_rest():
    """Gilbert-Elliott, 5 % lost in bursts of 20 on average: runs of up to 0.25 s are filled, the
    longer ones bridged. Before the fills took their level from as many samples as they replace,
    48 fills of this quiet stream stood one sample's noise off and the detector saw motion."""
    t, w, f, _, _ = rest(5, 300.0, vibration=False)
    for mask_seed in (502, 505):
        events = replay(settings(), t, w, f, kept(t.shape[0], "bursty", 0.05, mask_seed))
        rests = [e for e in events if isinstance(e, SegmentEnded) and e.rest_end_t_s - e.rest_start_t_s > 60]
        assert len(rests) == 1, [(e.rest_start_t_s, e.rest_end_t_s, e.cause) for e in rests]
        assert rests[0].used_end_t_s - rests[0].used_start_t_s > 295.0


def lossy_fixes(kind: str, fraction: float, masks: range):
    """The intact fix of one vibrating 150 s rest and its lossy fixes, one per loss pattern; each
    lossy rest is whole: it spans the intact one but for a late start of at most 2 s (a gap
    while the rest is being acquired empties the settle ring: StationarityDetector.resume; bursty
    mask 605 starts 1.45 s late)."""
    t, w, f, _, _ = rest(5, 150.0)
    st = settings()
    ref = main_fix(replay(st, t, w, f, np.ones(t.shape[0], bool)))
    fixes = [main_fix(replay(st, t, w, f, kept(t.shape[0], kind, fraction, k))) for k in masks]
    for fix in fixes:
        assert -1.0 < fix.t_start_s - ref.t_start_s < 2.0 and abs(fix.t_end_s - ref.t_end_s) < 1.0
    return ref, fixes


def shifts(kind: str, fraction: float, masks: range) -> np.ndarray:
    """(latitude, heading) of the lossy fixes (:func:`lossy_fixes`) minus the intact fix's, in the
    intact fix's sigmas, one row per loss pattern."""
    ref, fixes = lossy_fixes(kind, fraction, masks)
    rows = []
    for fix in fixes:
        turn_deg = (fix.heading_deg - ref.heading_deg + 180.0) % 360.0 - 180.0
        rows.append(((fix.lat_deg - ref.lat_deg) / ref.sigma_lat_deg, turn_deg / ref.sigma_heading_deg))
    return np.asarray(rows)


def test_random_losses_under_vibration_do_not_move_the_fix_on_average():
    """Ten independent 10 % losses of one vibrating rest: their mean latitude and heading within
    0.3 of the intact fix's sigmas (one loss moves them by about sqrt(0.1 / 0.9) = 0.33 of them)."""
    d = shifts("random", 0.10, range(500, 510))
    assert np.all(np.abs(d.mean(axis=0)) <= 0.3), d


def test_two_percent_lost_at_random_keeps_the_intact_fix():
    """sqrt(0.02 / 0.98) = 0.14 of a sigma is what 2 % of the data are worth; the fills' own
    errors (about 1.3-1.6 of a sample's noise under these tones) double it. Twelve loss patterns:
    rms shift within 0.35 of the intact fix's sigma, none beyond 0.75 (0.57 the largest seen)."""
    d = shifts("random", 0.02, range(520, 532))
    assert np.all(np.sqrt((d**2).mean(axis=0)) <= 0.35) and np.all(np.abs(d) <= 0.75), d


def test_bursty_loss_under_vibration_keeps_the_intact_fix():
    """Gilbert-Elliott, 5 % lost in bursts of 20 on average, 20 patterns of one vibrating rest
    (70-100 runs each, 2-14 of them too long to fill and bridged). 5 % of the data are worth
    sqrt(0.05 / 0.95) = 0.23 of a sigma, the fills' mean errors (about 1.4 times the noise of the
    samples they replace) and the tapers at the bridges add some: rms latitude and heading shifts
    within 0.5 of the intact fix's sigmas, none beyond 1.0 (0.25 and 0.30 rms, 0.44 and 0.81 the
    largest seen), and the heading's sigma within 0.7-1.3 of the intact one's (0.78-1.04: the
    pieces' scatter has other blocks and fewer degrees of freedom). Before a full cluster of gaps
    waited for AR_ORDER samples after its last run, one fill of 29 moved a heading 1.97 of the
    intact sigmas and its block scatter made the lossy sigma 2.5 times the intact one's."""
    ref, fixes = lossy_fixes("bursty", 0.05, range(600, 620))
    d = np.asarray([((x.lat_deg - ref.lat_deg) / ref.sigma_lat_deg,
                     ((x.heading_deg - ref.heading_deg + 180.0) % 360.0 - 180.0) / ref.sigma_heading_deg)
                    for x in fixes])
    assert np.all(np.sqrt((d**2).mean(axis=0)) <= 0.5) and np.all(np.abs(d) <= 1.0), d
    ratio = np.array([x.sigma_heading_deg / ref.sigma_heading_deg for x in fixes])
    assert np.all((ratio >= 0.7) & (ratio <= 1.3)), ratio


def test_a_long_run_of_fills_has_the_level_error_of_the_samples_it_replaces():
    """White noise (a quiet gyro), 48 samples lost: the mean error of the fills scatters as the
    mean of 48 samples would (1/sqrt(48) of a sample's sigma), not as that of the 12 after them."""
    errs = []
    for seed in range(150):
        x = np.random.default_rng(seed).standard_normal((1200, 6))
        t = np.arange(1200) / RATE_HZ
        keep = np.ones(1200, bool)
        keep[1000:1048] = False
        filler = GapFiller(1.0 / RATE_HZ)
        tm, xm, real, taken, gap = filler.feed(t[keep], x[keep])
        assert gap is None and taken == keep.sum() and tm.shape[0] == 1200  # every lost one filled
        errs.append(xm[~real].mean(axis=0) - x[~keep].mean(axis=0))
    spread = float(np.std(np.asarray(errs)))
    assert spread <= 1.5 / math.sqrt(48), spread  # 12 samples after: 1/sqrt(12) = 2 / sqrt(48)


def test_the_batch_means_sigma_holds_with_few_blocks():
    """White noise, 21 s of 2 s hops (about 10 block means): the mean's error in units of its own
    sigma has unit variance (Student's t scaled by nu / (nu - 2)); the plain scatter gave 1.29."""
    z2 = []
    for seed in range(400):
        x = np.random.default_rng(seed).standard_normal((2100, 6))
        stats = SegmentStats(100, 200, sample_period_s=0.01)
        stats.add(np.arange(2100) * 0.01, x[:, :3], x[:, 3:])
        s = stats.summary()
        assert s.noise_model == "batch means" and s.blocks < 12
        mean = np.concatenate([s.omega_b_rad_s, s.f_b_m_s2])
        var = np.concatenate([np.diag(s.cov_omega_rad2_s2), np.diag(s.cov_f_m2_s4)])
        z2.append(mean**2 / var)
    assert float(np.mean(z2)) == pytest.approx(1.0, abs=0.12)
    assert student_inflation(9) == pytest.approx(9 / 7) and student_inflation(2) == math.inf


def test_the_sample_rate_is_measured_through_lost_samples():
    """Half of the first 16 intervals of a run two or more periods long (20 % loss does that 1 run
    in 140): the rate is still 200 Hz, not the 100 Hz of the plain median, which made every rest of
    such a run a string of short ones."""
    t, w, f, _, _ = rest(6, 40.0)
    keep = np.ones(t.shape[0], bool)
    keep[1:33:4] = False  # intervals of 3 periods and of 1, 8 of each
    keep[2:33:4] = False
    p = Pipeline(settings())
    p.feed(ImuBatch(t[keep][:400], w[keep][:400], f[keep][:400], message="HIGHRES_IMU"))
    assert p.rate_hz == pytest.approx(RATE_HZ, rel=1e-9)
    jittered = t.copy()
    jittered[[3, 9]] -= 0.4 / RATE_HZ  # two stamps early: intervals of 0.6 and 1.4 periods
    p = Pipeline(settings())
    p.feed(ImuBatch(jittered[:400], w[:400], f[:400], message="HIGHRES_IMU"))
    assert p.rate_hz == pytest.approx(RATE_HZ, rel=1e-9)


def test_a_rest_in_pieces_pools_the_noise_of_all_of_them():
    """White noise in three pieces of 40 s (about 19 block means each): the sigma of the joined
    mean comes from all 54 degrees of freedom, not from one piece's 18: the error in its own sigma
    has unit variance and the reported variance scatters as sqrt(2 / 54) = 0.19, not 0.33."""
    z2, var = [], []
    for seed in range(200):
        x = np.random.default_rng(seed).standard_normal((12000, 6))
        t = np.arange(12000) * 0.01
        joined = PiecewiseStats(lambda: SegmentStats(100, 200, sample_period_s=0.01))
        for a in (0, 4000, 8000):
            joined.add(t[a:a + 4000], x[a:a + 4000, :3], x[a:a + 4000, 3:])
            joined.split()
        s = joined.summary()
        v = np.concatenate([np.diag(s.cov_omega_rad2_s2), np.diag(s.cov_f_m2_s4)])
        z2.append(np.concatenate([s.omega_b_rad_s, s.f_b_m_s2]) ** 2 / v)
        var.append(v)
    assert float(np.mean(z2)) == pytest.approx(1.0, abs=0.12)
    spread = np.std(np.asarray(var), axis=0) / np.mean(np.asarray(var), axis=0)
    assert np.all(spread < 0.25), spread
