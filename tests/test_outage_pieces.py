"""A rest cut into short pieces by bursty loss, and its outage test (issue 17: no rest split by
loss alone; a turn or a tilt during an outage still ends the rest).

Through bursty loss a rest is many short pieces (companion.solve.segment.PiecewiseStats). Each
piece's block scatter now adds its K - 1 degrees of freedom to the pooled covariance, however few
blocks it has (before, only pieces of 8 blocks or more did, and a rest whose pieces had 5-7 blocks
each was tested against the 8 blocks of one piece); the outage test shrinks the correlations of
that covariance toward zero by their own sampling noise (segment.shrink_correlations). And a
motion that begins inside an outage test's window ends the rest at the motion, not at the
outage's start, when the rows before it agree with the rest (companion.pipeline.Pipeline._close).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from helpers_operation import (
    SPAN_TOLERANCE_S,
    Phase,
    check_operation,
    draw_operation,
    run_operation,
    simulate_operation,
)

from companion.detect.stats import chi2_isf
from companion.pipeline import ImuBatch, Pipeline, SegmentEnded
from companion.solve.segment import (
    PiecewiseStats,
    SegmentStats,
    hann,
    outage_statistic,
    shrink_correlations,
)
from sitl_replay.imu import gauss_markov

THRESHOLD = chi2_isf(1e-6, 6)  # the pipeline's outage threshold (OUTAGE_FALSE_ALARM)


def _pieces(x: np.ndarray, rate_hz: float, lengths: list[int]) -> PiecewiseStats:
    """Samples x (n, 6) cut into pieces of these lengths; blocks of 2 s, tapers of 1 s."""
    t = np.arange(x.shape[0]) / rate_hz
    stats = PiecewiseStats(lambda: SegmentStats(round(rate_hz), round(2 * rate_hz),
                                                sample_period_s=1 / rate_hz))
    pos = 0
    for n in lengths:
        stats.add(t[pos:pos + n], x[pos:pos + n, :3], x[pos:pos + n, 3:])
        stats.split()
        pos += n
    return stats


def test_pieces_of_few_blocks_pool_them_into_an_honest_sigma_for_correlated_noise():
    """Gauss-Markov noise (tau 0.25 s, 10 Hz, sigma equal to the white noise's) in 12 pieces of
    7 s, each with 2 block means: the joined mean's error in units of its own sigma has a mean
    square within 1 +- 0.2 over 200 rests x 6 channels. The per-sample variance of the heaviest
    piece (the fallback when no piece had 8 blocks) claims about a third of the true variance."""
    rate, lengths = 10.0, [70] * 12
    n = sum(lengths)
    a = math.exp(-1.0 / (rate * 0.25))
    z2, fallback = [], []
    for seed in range(200):
        rng = np.random.default_rng(seed)
        x = rng.standard_normal((n, 6))
        x += gauss_markov(rng.standard_normal((n, 6)) * math.sqrt(1 - a * a), np.full(6, a),
                          rng.standard_normal(6))
        stats = _pieces(x, rate, lengths)
        s = stats.summary()
        assert s.noise_model == "batch means (12 pieces)" and s.blocks == 13
        err = np.concatenate([s.omega_b_rad_s, s.f_b_m_s2])  # the truth is 0
        var = np.concatenate([np.diag(s.cov_omega_rad2_s2), np.diag(s.cov_f_m2_s4)])
        z2.append(err * err / var)
        heavy = max((p.summary() for p in stats.pieces if p.n), key=lambda q: q.weight_sum)
        white = np.concatenate([np.diag(heavy.cov_omega_rad2_s2), np.diag(heavy.cov_f_m2_s4)])
        fallback.append(err * err / (white / heavy.variance_factor * s.variance_factor))
    assert float(np.mean(z2)) == pytest.approx(1.0, abs=0.2)
    assert float(np.mean(fallback)) > 2.5


def test_shrinking_keeps_the_variances_and_real_correlations_and_drops_noise_sized_ones():
    """(1 - lam) C + lam diag(C): the diagonal is C's; a correlation of 0.95 known from 1000
    degrees of freedom stays (lam = (2 + (1 - 0.95^2)^2) / 1000 / 0.95^2, 0.2 %), one of 0.2
    from 5 goes (lam = 1); a diagonal or a white-fallback covariance (dof <= 0) is returned as
    it is."""
    sd = np.array([1e-3, 2e-3, 5e-4])
    r = np.array([[1.0, 0.95, 0.0], [0.95, 1.0, 0.0], [0.0, 0.0, 1.0]])
    c = r * np.outer(sd, sd)
    kept = shrink_correlations(c, 1000)
    np.testing.assert_allclose(np.diag(kept), sd * sd, rtol=1e-12)
    lam = (2.0 + (1.0 - 0.95**2) ** 2) / 1000 / 0.95**2
    assert kept[0, 1] / (sd[0] * sd[1]) == pytest.approx(0.95 * (1.0 - lam), rel=1e-12)
    weak = np.array([[1.0, 0.2, 0.0], [0.2, 1.0, 0.0], [0.0, 0.0, 1.0]]) * np.outer(sd, sd)
    np.testing.assert_allclose(shrink_correlations(weak, 5), np.diag(sd * sd), rtol=1e-12)
    np.testing.assert_array_equal(shrink_correlations(np.diag(sd), 10), np.diag(sd))
    np.testing.assert_array_equal(shrink_correlations(c, -1), c)


def _full_form(pre, w: np.ndarray, f: np.ndarray) -> float:
    """The statistic with the covariance as estimated (no shrinking): d^T (C (1 + h / v))^-1 d
    for gyro and specific force, added."""
    h = hann(w.shape[0])
    h_factor = float((h * h).sum() / h.sum() ** 2)
    out = 0.0
    for before, cov, after in ((pre.omega_b_rad_s, pre.cov_omega_rad2_s2, w),
                               (pre.f_b_m_s2, pre.cov_f_m2_s4, f)):
        d = h @ after / h.sum() - before
        out += float(d @ np.linalg.solve(cov * (1.0 + h_factor / pre.variance_factor), d))
    return out


def _about(axis: np.ndarray, angle_rad: float) -> np.ndarray:
    """Rotation by angle_rad about a unit axis (Rodrigues)."""
    k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return np.eye(3) + math.sin(angle_rad) * k + (1.0 - math.cos(angle_rad)) * (k @ k)


MU = np.array([4e-5, -2e-5, -5e-5, 0.5, -0.3, -9.78])  # Earth rate; on ground tilted 3.4 deg
SD = np.array([3e-6, 3e-6, 3e-6, 2e-3, 2e-3, 2e-3])  # per sample, independent axes
RATE_HZ = 50.0
# one piece of 18 s (8 block means) and five of 9 s (3 each): 17 degrees of freedom pooled, 7
# when only pieces of 8 blocks counted
LENGTHS = [900] + [450] * 5


def _rest_and_after(rng) -> tuple:
    x = MU + rng.standard_normal((sum(LENGTHS), 6)) * SD
    after = MU + rng.standard_normal((round(RATE_HZ), 6)) * SD  # 1 s after the outage
    stats = _pieces(x, RATE_HZ, LENGTHS)
    return stats, after


def test_a_quiet_rest_of_short_pieces_rarely_fails_its_outage_test():
    """Monte Carlo, 1000 quiet rests of one long and five short pieces, 1 s of samples after an
    outage from the same sensor: the statistic exceeds the pipeline's threshold in at most 0.2 %
    of them; tested against the 8 block means of the long piece alone (how the pieces were pooled
    before), as estimated, it exceeds it in more than 1 % (Monte Carlo of that case: 2.4 %)."""
    rng = np.random.default_rng(17)
    trials, new, old = 1000, 0, 0
    for _ in range(trials):
        stats, after = _rest_and_after(rng)
        pre = stats.summary()
        assert pre.blocks == 18
        new += outage_statistic(pre, after[:, :3], after[:, 3:]) > THRESHOLD
        long = stats.pieces[0].summary()
        assert long.blocks == 8
        scale = pre.variance_factor / long.variance_factor
        alone = pre._replace(cov_omega_rad2_s2=long.cov_omega_rad2_s2 * scale,
                             cov_f_m2_s4=long.cov_f_m2_s4 * scale, blocks=long.blocks)
        old += _full_form(alone, after[:, :3], after[:, 3:]) > THRESHOLD
    assert new <= 0.002 * trials, new
    assert old > 0.01 * trials, old


@pytest.mark.parametrize("motion", ["turn 1 deg", "tilt 0.1 deg"])
def test_a_turn_or_a_tilt_during_the_outage_of_a_rest_of_short_pieces_ends_it(motion):
    """The same rests (200), the vehicle turned in place by 1 deg (about its own z axis, the
    normal of the ground it stands on, tilted 3.4 deg: gravity seen 10 mm/s^2 turned) or tilted
    by 0.1 deg while the stream was silent: every one of them fails the outage test. (A turn
    about the true vertical is seen by the gyro alone: the Earth rate's horizontal part turned,
    1e-6 rad/s a degree.)"""
    rng = np.random.default_rng(29)
    down = -MU[3:] / np.linalg.norm(MU[3:])
    level = np.cross(down, [1.0, 0.0, 0.0])
    rot = (_about(np.array([0.0, 0.0, 1.0]), math.radians(1.0)) if motion == "turn 1 deg"
           else _about(level / np.linalg.norm(level), math.radians(0.1)))
    lowest = math.inf
    for _ in range(200):
        stats, after = _rest_and_after(rng)
        w, f = after[:, :3] @ rot.T, after[:, 3:] @ rot.T  # the rest's vectors seen turned
        lowest = min(lowest, outage_statistic(stats.summary(), w, f))
    assert lowest > 2 * THRESHOLD, lowest


PHASES = (Phase("taxi", 15.0, 30.0, 40.0), Phase("rest", 40.0), Phase("turn", 8.0, 60.0),
          Phase("rest", 40.0), Phase("drive_off", 6.0, 0.0, 20.0))
OUTAGE_S, BEFORE_TURN_S = 2.8, 0.8


def _outage_before_the_turn(turn_in_outage_deg: float):
    """A navigation-grade operation (a rest on ground tilted by 3 deg, a turn in place, a
    rest), the stream silent for 2.8 s ending 0.8 s before the turn begins; the vehicle turned by
    turn_in_outage_deg in it (the samples from then to the turn seen rotated about the body's z
    axis, the ground's normal). (segments, the truth's first rest, the outage's first and last
    silent instants)."""
    op = draw_operation(4, grade="navigation", vibration="off", loss="none", sighting="configured")
    sim = simulate_operation(dataclasses.replace(op, phases=PHASES, landmarks=(), roll_deg=1.5,
                                                 pitch_deg=-2.6))
    rest = sim.rests[0]
    t, w, f = sim.t_s, sim.omega_b_rad_s.copy(), sim.f_b_m_s2.copy()
    lo, hi = rest.t_end_s - BEFORE_TURN_S - OUTAGE_S, rest.t_end_s - BEFORE_TURN_S
    if turn_in_outage_deg:
        after = (t >= hi) & (t < rest.t_end_s)
        rot = _about(np.array([0.0, 0.0, 1.0]), math.radians(turn_in_outage_deg))
        w[after], f[after] = w[after] @ rot.T, f[after] @ rot.T
    keep = (t < lo) | (t >= hi)
    t, w, f = t[keep], w[keep], f[keep]
    pipe, events = Pipeline(sim.settings), []
    for i in range(0, t.shape[0], 37):
        events += pipe.feed(ImuBatch(t[i:i + 37], w[i:i + 37], f[i:i + 37]))
    events += pipe.finish()
    segs = [e for e in events if isinstance(e, SegmentEnded)
            and e.rest_end_t_s > rest.t_start_s and e.rest_start_t_s < rest.t_end_s]
    return segs, rest, lo, hi


def test_a_turn_that_begins_just_after_an_outage_ends_the_rest_at_the_turn():
    """The motion arrives inside the outage test's 1 s window: the rows before it agree with the
    rest, so the rest ends at the turn (within SPAN_TOLERANCE_S of the truth), not 3.6 s early
    at the outage's start."""
    segs, rest, _, _ = _outage_before_the_turn(0.0)
    assert len(segs) == 1, segs
    assert abs(segs[0].rest_end_t_s - rest.t_end_s) < SPAN_TOLERANCE_S, (segs[0], rest)
    assert segs[0].cause == "motion"


def test_a_turn_in_the_outage_still_ends_the_rest_at_the_outage_when_motion_follows():
    """The same, the vehicle turned by 1 deg while the stream was silent: the rows before the
    motion disagree with the rest, and it ends where the stream stopped."""
    segs, _, lo, _ = _outage_before_the_turn(1.0)
    assert len(segs) == 1, segs
    assert segs[0].rest_end_t_s <= lo + 0.02, (segs[0], lo)


@pytest.mark.parametrize("seed", [378, 570, 411])
def test_the_bench_operations_split_by_loss_alone_are_whole(seed):
    """The operations of bench/bench_honesty.py whose rest was split at an outage test (378,
    570: bursty loss, pooled covariances of 8 block means) or cut 3.6 s short by a turn 0.8 s
    after an outage (411): every rest whole and within SPAN_TOLERANCE_S of the truth."""
    run = run_operation(simulate_operation(draw_operation(seed)))
    assert not check_operation(run), check_operation(run)
