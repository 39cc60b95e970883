"""A rest that begins at the end of a braking, through bursty loss: it begins where the vehicle
stopped, and its first blocks do not end it.

Closed-form drive: raised-cosine speed (dv/dt = -(v pi / 2 T) sin(pi tau / T) over the last T
seconds before the stop), ride shake above 10 Hz in proportion to the speed, then a rest. A gap
of lost samples longer than the gap filler fills (the detector resumes after it) is put at each
position across the braking in turn: the rest's onset must not come before the stop, less the
low-pass's reach (the trapezoid sees the braking for a window after it). And the operation of
tests/helpers_operation.py where this split a rest (seed 2189: bursty loss, no vibration).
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

from companion.detect.parts import Acquisition, BlockTest, NoiseModel
from companion.detect.stationarity import DetectorConfig, StationarityDetector, chi2_isf
from companion.settings import DetectorSettings

RATE_HZ = 100.0
EDGE_S = 4.0  # speed-up and braking
CRUISE_M_S = 1.85
G_M_S2 = 9.80
PITCH_X_M_S2 = 0.786  # gravity's share on x at rest (a pitched body)


def _shake(rng: np.random.Generator, n: int) -> np.ndarray:
    spec = np.fft.rfft(rng.standard_normal((n, 6)), axis=0)
    spec[np.fft.rfftfreq(n, 1.0 / RATE_HZ) < 10.0] = 0.0
    x = np.fft.irfft(spec, n, axis=0)
    return x / x.std(axis=0)


def _drive(n: int, cruise_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Speed and along-track acceleration over n samples of a drive: raised-cosine edges."""
    u = np.arange(n) / RATE_HZ
    total = n / RATE_HZ
    k = math.pi / EDGE_S
    r, dr = np.ones(n), np.zeros(n)
    up, down = u < EDGE_S, u > total - EDGE_S
    r[up], dr[up] = 0.5 * (1 - np.cos(k * u[up])), 0.5 * k * np.sin(k * u[up])
    tau = total - u[down]  # time to the stop
    r[down], dr[down] = 0.5 * (1 - np.cos(k * tau)), -0.5 * k * np.sin(k * tau)
    return CRUISE_M_S * r, CRUISE_M_S * dr


def drive_into_rest(seed: int, rests_s: tuple[float, ...] = (20.0, 12.0), cruise_s: float = 6.0):
    """(t, omega, f, t_stop): drive, rest, drive, rest .. (body pitched, no turn); t_stop is the
    start of the last rest. Every rest but none before the first drive begins at a braking."""
    rng = np.random.default_rng(seed)
    drive_n = round((2 * EDGE_S + cruise_s) * RATE_HZ)
    speed, acc = [], []
    for rest_s in rests_s:
        v, a = _drive(drive_n, cruise_s)
        speed += [v, np.zeros(round(rest_s * RATE_HZ))]
        acc += [a, np.zeros(round(rest_s * RATE_HZ))]
    speed, acc = np.concatenate(speed), np.concatenate(acc)
    n = speed.shape[0]
    t = np.arange(n) / RATE_HZ
    env = np.clip(speed / 0.5, 0.0, 1.0)[:, None]
    ride = _shake(rng, n) * np.array([0.005] * 3 + [0.15] * 3) * env
    omega = rng.normal(0.0, 2e-4, (n, 3)) + ride[:, :3]
    f = np.column_stack([PITCH_X_M_S2 + acc, np.zeros(n), np.full(n, -G_M_S2)])
    f = f + rng.normal(0.0, 2e-3, (n, 3)) + ride[:, 3:]
    return t, omega, f, float(t[n - round(rests_s[-1] * RATE_HZ)])


def detector() -> StationarityDetector:
    return StationarityDetector(DetectorConfig.for_rate(RATE_HZ, DetectorSettings()))


def rests_with_gap(t, omega, f, gap_at: int, gap_len: int) -> list[tuple[float, str]]:
    """The detector over the samples, less [gap_at, gap_at + gap_len) (it resumes after the
    gap): (onset time, kind) of each rest and motion."""
    det = detector()
    keep = np.ones(t.shape[0], dtype=bool)
    keep[gap_at:gap_at + gap_len] = False
    times = t[keep]
    out = []
    for lo, hi in ((0, gap_at), (gap_at + gap_len, t.shape[0])):
        if lo > 0:
            det.resume()
        out += [(float(times[tr.onset_index]), tr.kind) for tr in det.process(omega[lo:hi], f[lo:hi])]
    return out


def final_rest(trs: list[tuple[float, str]]) -> float:
    """Onset of the rest in force at the end of the log (a steady speed or acceleration is a
    rest to an IMU: the drive may hold short ones, each ended by the next change)."""
    assert trs and trs[-1][1] == "rest", trs
    return trs[-1][0]


def test_lossless_braking_into_rest_starts_the_rest_at_the_stop():
    t, omega, f, t_stop = drive_into_rest(1)
    trs = [(float(t[tr.onset_index]), tr.kind) for tr in detector().process(omega, f)]
    assert abs(final_rest(trs) - t_stop) < 0.5, trs


def test_a_gap_anywhere_in_the_braking_does_not_start_the_rest_early():
    """0.36 s and 0.6 s gaps (Gilbert-Elliott bursts of 36 and 60 frames), starting every 3
    samples over the last 3 s of the braking: the rest in force at the end begins at the stop
    (within the trapezoid's 0.3 s and a block). The acquisition test could pass in the braking
    and hold to the end, the braking in the rest's mean: on a block straddling the gap (its
    straight-line fit took the change of y across the gap for noise; 2.9 s early) and on a
    settle ring across the gap (blocks either side of the deceleration's peak agreeing; 2.5 s
    early; a join test of each block against the other side's mean alone let 0.6 s gaps
    start it 3.0 s early: Acquisition._joins also tests each side for a trend)."""
    early = []
    for seed in (2, 3):
        t, omega, f, t_stop = drive_into_rest(seed)
        stop = round(t_stop * RATE_HZ)
        for length in (36, 60):
            for gap_at in range(stop - 300, stop - 30, 3):
                onset = final_rest(rests_with_gap(t, omega, f, gap_at, length))
                if abs(onset - t_stop) > 0.5:
                    early.append((seed, length, gap_at - stop, round(t_stop - onset, 2)))
    assert not early, f"rest began off the stop (seed, gap, gap start - stop, seconds early): {early}"


def test_block_test_right_after_acquisition_counts_the_uncertainty_of_r():
    """r of a new rest is the mean of J settle blocks, so the next block mean differs from it
    with variance sigma_b^2 (1 + 1/J), not sigma_b^2 (independent blocks). Monte Carlo over
    Gaussian block means whose variance the within-block noise predicts exactly (kappa times
    it): with the prior's weights 1 / sigma_b^2, the block test at the chi-square(6) 1 %
    quantile must reject no more than 1 % of true rests (without r's variance it rejects
    P(chi2(6) > 16.81 / 1.25) = 3.7 %), and must still see a block 8 sigma_b off on one axis.
    At the end of a braking the oldest settle block can be that far off under the ride's
    shake: the rest then ended on its second block (seed 2189 of tests/helpers_operation.py,
    once its gap was fixed)."""
    cfg = DetectorConfig.for_rate(RATE_HZ, DetectorSettings())
    noise = NoiseModel(cfg.half_window, cfg.block_len, 0.0, 0.0)
    sb = 1e7  # block-mean sigma, trapezoid units (far above the floors)
    var_line = [sb * sb / noise.kappa * (1.0 - noise.kappa_line)] * 6  # kappa * within = sb^2
    var = [sb * sb / noise.kappa] * 6
    level = np.array([3e9, -2e9, 1e9, 7e10, 1e10, -9e11])
    gamma = chi2_isf(0.01, 6)
    rng = np.random.default_rng(17)
    trials, rejected, seen = 0, 0, 0
    for _ in range(20000):
        acq = Acquisition(cfg, noise)
        start = None
        for mu in (level + sb * rng.standard_normal((cfg.settle_blocks, 6))).tolist():
            start = acq.update(mu, var, var_line, False)
        if start is None:  # the settle test's own rejections (1e-3): retried in a detector
            continue
        trials += 1
        test = BlockTest(gamma)
        test.learn([1.0 / (sb * sb)] * 6)
        nxt = level + sb * rng.standard_normal(6)
        rejected += test.fails(nxt.tolist(), start.r, False, None, start.r_var)
        off = nxt + np.array([0, 0, 0, 8.0 * sb, 0, 0])
        seen += test.fails(off.tolist(), start.r, False, None, start.r_var)
    assert trials > 19000
    rate = rejected / trials
    assert rate <= 0.01 + 3 * math.sqrt(0.01 * 0.99 / trials), rate
    assert seen / trials > 0.9, seen / trials


def test_seed_2189_bursty_loss_keeps_each_rest_whole():
    """The operation whose third rest was acquired in the braking through a gap and split by
    the outage test 65 s later: with and without its loss, one detected rest per true rest,
    at its start and end, and no rest ends inside a true one."""
    for loss in (None, "none"):
        sim = simulate_operation(draw_operation(2189, loss=loss))
        run = run_operation(sim)
        assert not check_operation(run), check_operation(run)
        inside = [(s.rest_start_t_s, s.rest_end_t_s, s.cause) for s in run.segments
                  for r in sim.rests
                  if r.t_start_s + SPAN_TOLERANCE_S < s.rest_end_t_s < r.t_end_s - SPAN_TOLERANCE_S]
        assert not inside, f"{sim.op.label()}: rests ended at rest: {inside}"
