"""A rest whose first second is cut by gaps of lost samples begins where the vehicle stopped.

Rest is J quiet blocks (``[detector] settle_s``). A gap used to empty the settle ring, so at
15-20 % bursty loss (a gap every second) a rest began only after the last gap that left less
than settle_s of samples: 3.3-5.7 s late (seeds 172, 370, 411, 2221 of tests/helpers_operation.py).
Now the blocks before a gap stay in the ring, and a ring across a gap must pass a join test
(companion.detect.parts.Acquisition._joins): no trend on either side, and every block on one side
within the other side's mean, on the quieter side's noise. A braking must still never be taken
for a rest (tests/test_braking_rest.py sweeps gaps across one).
"""

from __future__ import annotations

import math

import numpy as np
from helpers_operation import (
    SPAN_TOLERANCE_S,
    check_operation,
    draw_operation,
    run_operation,
    simulate_operation,
)
from test_braking_rest import RATE_HZ, detector, drive_into_rest, final_rest

from companion.detect.parts import JOIN_REJECT_PROBABILITY, Acquisition, NoiseModel
from companion.detect.stationarity import DetectorConfig
from companion.settings import DetectorSettings


def onsets_with_gaps(t, omega, f, gaps: list[tuple[int, int]]) -> list[tuple[float, str]]:
    """The detector over the samples less each gap [a, a + length) (it resumes after each):
    (onset time, kind) of each transition."""
    det = detector()
    keep = np.ones(t.shape[0], dtype=bool)
    for a, length in gaps:
        keep[a:a + length] = False
    times = t[keep]
    edges = [0, *[x for a, length in gaps for x in (a, a + length)], t.shape[0]]
    out = []
    for k, (lo, hi) in enumerate(zip(edges[0::2], edges[1::2], strict=True)):
        if k:
            det.resume()
        out += [(float(times[tr.onset_index]), tr.kind) for tr in det.process(omega[lo:hi], f[lo:hi])]
    return out


def test_gaps_in_the_first_seconds_after_the_stop_do_not_delay_the_rest():
    """Gaps of 0.4, 0.6 and 0.3 s starting 0.3, 1.6 and 2.9 s after a braking's stop (the
    pattern of seed 172): no stretch of 1 s of samples until the last gap, so emptying the ring
    at each gap began the rest after it, 3.2 s after the stop (all 6 drives). Joined across the
    second gap (the 0.9 s of samples before it lie in the rest's edge trim), the rest begins
    after the first gap, 0.7 s after the stop, unless a test rejects the join by chance (one
    drive in 12: 2.45 s); never before the stop, and always within SPAN_TOLERANCE_S of it."""
    late = []
    for seed in range(2, 8):
        t, omega, f, t_stop = drive_into_rest(seed)
        stop = round(t_stop * RATE_HZ)
        gaps = [(stop + 30, 40), (stop + 160, 60), (stop + 290, 30)]
        onset = final_rest(onsets_with_gaps(t, omega, f, gaps)) - t_stop
        assert -0.1 <= onset < SPAN_TOLERANCE_S, (seed, onset)
        late += [onset] if onset > 1.0 else []
    assert len(late) <= 1, late


def test_a_ring_across_a_gap_at_rest_is_joined_as_often_as_its_tests_allow():
    """Monte Carlo over block means whose variance the within-block noise predicts exactly
    (kappa times it; independent blocks, as either side of a gap are): a ring of J blocks with a
    gap after block p, at rest throughout, fails the join for at most the tests' false-rejection
    probability summed over what is tested at one gap (two slopes, J blocks against the other
    side's mean: JOIN_REJECT_PROBABILITY each), and a step of 8 block sigmas on one axis across
    the gap is seen, and mostly a slope of 4 sigmas a block on the side with more blocks."""
    cfg = DetectorConfig.for_rate(RATE_HZ, DetectorSettings())
    noise = NoiseModel(cfg.half_window, cfg.block_len, 0.0, 0.0)
    j, b = cfg.settle_blocks, cfg.block_len
    sb = 1e7  # block-mean sigma, trapezoid units (far above the floors)
    var_line = [sb * sb / noise.kappa * (1.0 - noise.kappa_line)] * 6  # kappa * within = sb^2
    var = [sb * sb / noise.kappa] * 6
    level = np.array([3e9, -2e9, 1e9, 7e10, 1e10, -9e11])
    rng = np.random.default_rng(23)
    trials, rejected, step_seen, slope_seen = 0, 0, 0, 0

    def ring(means, p):
        acq = Acquisition(cfg, noise)
        for k, mu in enumerate(means):
            start = k * b + (0 if k < p else 2 * b)  # a gap of 2 blocks before block p
            acq.update(list(mu), var, var_line, False, start, p * b + 2 * b - 1 if k >= p else 0)
        return list(acq.ring)

    for _ in range(3000):
        p = int(rng.integers(1, j))
        means = level + sb * rng.standard_normal((j, 6))
        blocks = ring(means, p)
        within = [sb * sb / noise.kappa] * 6
        trials += 1
        rejected += not acq_joins(cfg, noise, blocks, within)
        step = means.copy()
        step[p:, 3] += 8.0 * sb
        step_seen += not acq_joins(cfg, noise, ring(step, p), within)
        slope = means.copy()  # a trend on the side with more blocks
        side = slice(0, p) if p >= j - p else slice(p, j)
        slope[side, 4] += 4.0 * sb * np.arange(slope[side].shape[0])
        slope_seen += not acq_joins(cfg, noise, ring(slope, p), within)
    bound = (2 + j) * JOIN_REJECT_PROBABILITY
    rate = rejected / trials
    assert rate <= bound + 3 * math.sqrt(bound * (1 - bound) / trials), rate
    assert rate > 0.2 * JOIN_REJECT_PROBABILITY  # the test does test
    assert step_seen / trials > 0.9, step_seen / trials
    assert slope_seen / trials > 0.75, slope_seen / trials


def acq_joins(cfg, noise, blocks, within) -> bool:
    acq = Acquisition(cfg, noise)
    acq.trim_len = 10**9  # the edge-trim bound aside: the statistics only
    return acq._joins(blocks, within)


def test_seed_172_first_rest_starts_at_the_stop_through_bursty_loss():
    """The operation whose first rest began 3.3 s late (19 % bursty loss, gaps of 0.4, 0.6 and
    0.3 s in the 3 s after the stop): every rest whole and within SPAN_TOLERANCE_S of the truth,
    as its lossless twin's."""
    sim = simulate_operation(draw_operation(172))
    assert sim.lost > 0.1 * sim.samples
    run = run_operation(sim)
    assert not check_operation(run), check_operation(run)
