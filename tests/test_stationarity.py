"""Stationarity detection: exact building blocks, split invariance, decisions on simulated truth."""

import copy
import dataclasses
import itertools
import math
from fractions import Fraction

import numpy as np
import pytest
from helpers_sim import rest_scenario
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.detect.parts import Acquisition, NoiseModel, RestReference, RestStart
from companion.detect.stationarity import (
    ACCEL_QUANTUM_M_S2,
    GYRO_QUANTUM_RAD_S,
    DetectorConfig,
    LowPass,
    StationarityDetector,
    _round_div,
    block_moments,
    block_moments_many,
    chi2_isf,
    chi2_sf,
    quantize,
    trapezoid_weights,
)
from companion.settings import DetectorSettings
from sitl_replay.grades import grade
from sitl_replay.imu import Vibration, simulate

# The durations the tests use (the pipeline's defaults, written out: the tests do not read them).
DURATIONS = DetectorSettings(
    window_s=0.1,
    block_s=0.25,
    settle_s=1.0,
    edge_trim_s=1.0,
    reference_s=60.0,
    false_alarm=1e-9,
    max_rate_deg_s=5.0,
    max_jitter_deg_s=0.5,
    max_jitter_m_s2=0.3,
)


def detector(rate_hz: float, gyro_lsb_rad_s: float = 0.0, accel_lsb_m_s2: float = 0.0,
             **kw) -> StationarityDetector:
    cfg = DetectorConfig.for_rate(rate_hz, dataclasses.replace(DURATIONS, **kw),
                                  gyro_lsb_rad_s=gyro_lsb_rad_s, accel_lsb_m_s2=accel_lsb_m_s2)
    return StationarityDetector(cfg)


def run_steps(det: StationarityDetector, w: np.ndarray, f: np.ndarray) -> list:
    out = []
    for wi, fi in zip(w.tolist(), f.tolist(), strict=True):
        tr = det.step(*wi, *fi)
        if tr is not None:
            out.append(tr)
    return out


# ----------------------------------------------------------------------------- building blocks


@pytest.mark.parametrize(
    "dof, p, x",
    [
        (1, 0.05, 3.841459),
        (6, 0.05, 12.591587),
        (6, 0.001, 22.457744),
        (18, 0.05, 28.869299),
        (18, 0.001, 42.312396),
        (3, 0.5, 2.365974),
    ],
)
def test_chi_square_quantiles_match_the_tables(dof, p, x):
    assert chi2_isf(p, dof) == pytest.approx(x, rel=1e-6)
    assert chi2_sf(x, dof) == pytest.approx(p, rel=1e-5)


def test_chi_square_tail_has_the_closed_form_of_even_dof():
    for x in (1.0, 30.0, 80.0):  # dof 6: exp(-x/2) (1 + x/2 + x^2/8)
        assert chi2_sf(x, 6) == pytest.approx(math.exp(-x / 2) * (1 + x / 2 + x * x / 8), rel=1e-12)
    with pytest.raises(ValueError, match="probability"):
        chi2_isf(0.0, 6)


@settings(max_examples=40, deadline=None)
@given(
    m=st.integers(1, 12),
    n=st.integers(1, 200),
    cuts=st.lists(st.integers(1, 199), max_size=6),
    seed=st.integers(0, 2**16),
)
def test_lowpass_is_the_exact_trapezoid_for_any_split(m, n, cuts, seed):
    rng = np.random.default_rng(seed)
    v = rng.integers(-(2**38), 2**38, size=(6, n))
    # truth: direct convolution with the taps, in exact Python integers
    taps = [int(x) for x in trapezoid_weights(m)]
    rows = v.tolist()
    truth = [
        [sum(taps[j] * row[k - j] for j in range(len(taps)) if k - j >= 0) for k in range(n)]
        for row in rows
    ]
    lp = LowPass(m)
    out, edges = [], [0, *sorted(c for c in cuts if c < n), n]
    for a, b in itertools.pairwise(edges):
        if b - a == 1:
            out.append(np.array(lp.step(*v[:, a].tolist()), dtype=np.int64)[:, None])
        else:
            out.append(lp.run(v[:, a:b]))
    assert np.concatenate(out, axis=1).tolist() == truth


def test_quantize_truncates_like_int_and_flags_saturation():
    w = np.array([[1e-5, -1e-5, 3.3], [32.767, 0.0, 0.0], [100.0, 0.0, 0.0]])
    f = np.array([[0.1, -0.2, -9.8], [0.0, 0.0, -9.8], [0.0, 0.0, -9.8]])
    v, forced = quantize(w, f, gyro_lsb_rad_s=1e-3, accel_lsb_m_s2=9.80665e-3)
    assert v[:, 0].tolist() == [int(x / GYRO_QUANTUM_RAD_S) for x in w[0]] + [
        int(x / ACCEL_QUANTUM_M_S2) for x in f[0]
    ]
    assert forced.tolist() == [False, True, True]  # 32767 LSB: int16 saturated; 100 rad/s: clipped
    _, forced_float = quantize(w, f)
    assert forced_float.tolist() == [False, False, True]  # float fields do not saturate at 32767


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.sampled_from([1e-4, 1.0, 32.7665, 32.7675, 64.0, 64.5, 400.0]),
                          st.integers(0, 5), st.sampled_from([1.0, -1.0])), max_size=12),
       st.booleans())
def test_quantize_matches_the_one_sample_rule(spikes, int16):
    # the array path screens with the batch's largest magnitudes; each sample must still get
    # exactly the step() rule: clip, saturation at 32767 LSB (int16 fields only), int() truncation
    lsb_g, lsb_a = (1e-3, 9.80665e-3) if int16 else (0.0, 0.0)
    rng = np.random.default_rng(len(spikes))
    x = rng.standard_normal((len(spikes) + 3, 6)) * 1e-2
    for i, (mag, ch, sign) in enumerate(spikes):
        x[i, ch] = sign * mag * (1.0 if ch < 3 else 4.0)
    v, forced = quantize(x[:, :3], x[:, 3:], gyro_lsb_rad_s=lsb_g, accel_lsb_m_s2=lsb_a)
    for k, row in enumerate(x.tolist()):
        clip = [64.0] * 3 + [256.0] * 3
        sat = [32766.5 * lsb_g] * 3 + [32766.5 * lsb_a] * 3
        want_forced = any(abs(r) > c or (s > 0 and abs(r) >= s)
                          for r, c, s in zip(row, clip, sat, strict=True))
        assert bool(forced[k]) == want_forced
        clipped = [min(max(r, -c), c) for r, c in zip(row, clip, strict=True)]
        q = [GYRO_QUANTUM_RAD_S] * 3 + [ACCEL_QUANTUM_M_S2] * 3
        assert v[:, k].tolist() == [int(r / qq) for r, qq in zip(clipped, q, strict=True)]


@settings(max_examples=30, deadline=None)
@given(
    b=st.sampled_from([4, 5, 37, 250, 2048]),
    scale=st.sampled_from([1, 1000, 2**30, 2**45]),
    offset=st.integers(-(2**58), 2**58),
    seed=st.integers(0, 2**16),
)
def test_block_moments_match_exact_rational_arithmetic(b, scale, offset, seed):
    rng = np.random.default_rng(seed)
    y = (rng.standard_normal((6, b)) * scale).astype(np.int64) + offset
    means, variances, detrended = block_moments(y)
    k = [Fraction(i) for i in range(b)]
    k_mean = sum(k) / b
    for c, row in enumerate(y.tolist()):
        mean = Fraction(sum(row), b)
        var = sum((Fraction(x) - mean) ** 2 for x in row) / b
        sxy = sum((ki - k_mean) * (x - mean) for ki, x in zip(k, row, strict=True))
        sxx = sum((ki - k_mean) ** 2 for ki in k)
        resid = var - sxy * sxy / sxx / b  # least-squares line: RSS / b
        span = max(row) - min(row)
        tol = Fraction(span * span, 2**18) + 1
        assert abs(Fraction(means[c]) - mean) <= Fraction(span, 2**19) + abs(mean) * Fraction(
            1, 2**52
        )
        assert abs(Fraction(variances[c]) - var) <= tol
        assert abs(Fraction(detrended[c]) - resid) <= tol


def test_configuration_in_samples():
    cfg = DetectorConfig.for_rate(200.0, DURATIONS)
    assert (
        cfg.half_window,
        cfg.block_len,
        cfg.settle_blocks,
        cfg.trim_blocks,
        cfg.reference_blocks,
    ) == (10, 50, 4, 4, 240)
    slow = DetectorConfig.for_rate(2.0, DURATIONS)
    assert (slow.half_window, slow.block_len, slow.settle_blocks) == (
        1,
        4,
        2,
    )  # still works at 2 Hz
    with pytest.raises(ValueError, match="rate_hz"):
        DetectorConfig.for_rate(0.0, DURATIONS)


# ----------------------------------------------------------------------------- decisions



ENGINE = Vibration(37.3, (2.0, 1.5, 2.0), (0.05, 0.03, 0.02))  # strong: 2 m/s^2, 0.05 rad/s


@pytest.fixture(scope="module")
def taxi_rest_drive_off():
    scn = rest_scenario(
        stationary_s=60.0, taxi_s=12.0, taxi_speed_m_s=2.0, drive_off_s=2.0, drive_off_speed_m_s=3.0
    )
    return simulate(scn, grade("navigation"), 200.0, 5, vibration=ENGINE)


def phase(sim, kind):
    return next(p for p in sim.phases if p.kind == kind)


def test_taxi_rest_drive_off_with_the_engine_running(taxi_rest_drive_off):
    sim = taxi_rest_drive_off
    rest, go = phase(sim, "stationary"), phase(sim, "drive_off")
    det = detector(sim.rate_hz)
    trs = det.process(sim.omega_b_rad_s, sim.f_b_m_s2)
    t = sim.t_s
    inside = [tr for tr in trs if rest.t_start_s - 1.0 <= t[tr.index] <= go.t_start_s + 0.5]
    kinds = [tr.kind for tr in inside]
    assert kinds == ["rest", "motion"], [(tr.kind, t[tr.index]) for tr in trs]
    acquired, moved = inside
    # the rest began when the braking ended (its tail is a few cm/s^2: a fraction of a second)
    assert abs(t[acquired.onset_index] - rest.t_start_s) < 0.6
    assert t[acquired.index] - rest.t_start_s < 2.0  # declared after ~settle_s of quiet data
    delay = t[moved.index] - go.t_start_s
    assert 0.0 < delay < 0.1, delay  # first moving sample: 2 m/s^2 of vibration hides less


def test_per_sample_path_decides_exactly_like_the_array_path(taxi_rest_drive_off):
    sim = taxi_rest_drive_off
    w, f = sim.omega_b_rad_s[:6000], sim.f_b_m_s2[:6000]
    whole = detector(sim.rate_hz).process(w, f)
    det = detector(sim.rate_hz)
    rng = np.random.default_rng(2)
    mixed, i = [], 0
    while i < w.shape[0]:
        k = int(rng.choice([1, 1, 3, 50, 377]))
        if k == 1:
            tr = det.step(*w[i].tolist(), *f[i].tolist())
            mixed += [tr] if tr is not None else []
        else:
            mixed += det.process(w[i : i + k], f[i : i + k])
        i += k
    assert mixed == whole and len(whole) >= 3
    assert run_steps(detector(sim.rate_hz), w, f) == whole


@pytest.mark.parametrize("name", ["consumer", "industrial", "tactical", "navigation"])
def test_no_false_motion_over_a_long_rest(name):
    """15 min at rest with the engine running, every grade's own noise, drift and bias."""
    scn = rest_scenario(stationary_s=900.0)
    sim = simulate(
        scn,
        grade(name),
        100.0,
        11,
        vibration=Vibration(37.3, (0.3, 0.3, 0.5), (0.005, 0.005, 0.002)),
    )
    det = detector(sim.rate_hz)
    trs = det.process(sim.omega_b_rad_s, sim.f_b_m_s2)
    assert [tr.kind for tr in trs] == ["rest"], [(tr.kind, sim.t_s[tr.index]) for tr in trs]
    assert sim.t_s[trs[0].index] < sim.t_s[0] + 2.0


def test_threshold_comes_from_the_measured_noise():
    """White noise only: the detector's noise scale is the trapezoid's white-noise sigma."""
    rate, n = 100.0, 6000
    rng = np.random.default_rng(4)
    sigma = np.array([1e-4, 2e-4, 3e-4, 1e-3, 2e-3, 3e-3])
    x = rng.standard_normal((n, 6)) * sigma + [7e-5, 0.0, -5e-5, 0.1, 0.2, -9.8]
    det = detector(rate)
    assert [tr.kind for tr in det.process(x[:, :3], x[:, 3:])] == ["rest"]
    taps = trapezoid_weights(det.cfg.half_window)
    expected = sigma * math.sqrt((taps**2).sum()) / taps.sum()
    np.testing.assert_allclose(det.rest_sigma_si(), expected, rtol=0.2)
    np.testing.assert_allclose(
        det.rest_mean_si(), [7e-5, 0.0, -5e-5, 0.1, 0.2, -9.8], atol=3 * expected.max()
    )
    # a step of 12 sigma (of the low-passed signal) in one axis is motion, within the window
    step = x[-300:].copy()
    step[150:, 4] += 12 * expected[4]
    trs = det.process(step[:, :3], step[:, 3:])
    assert trs[0].kind == "motion"  # (then the new level is a new rest)
    assert 0 <= trs[0].index - (n + 150) < 2 * det.cfg.half_window


def test_saturated_int16_sample_is_motion_on_that_sample():
    rate, n = 50.0, 1500
    rng = np.random.default_rng(5)
    w = np.trunc((rng.standard_normal((n, 3)) * 2e-3) / 1e-3) * 1e-3
    f = np.trunc((rng.standard_normal((n, 3)) * 0.02 + [0, 0, -9.8]) / 9.80665e-3) * 9.80665e-3
    w[1200, 1] = 32.767  # the int16 field is pinned at +32767 mrad/s
    det = detector(rate, gyro_lsb_rad_s=1e-3, accel_lsb_m_s2=9.80665e-3)
    trs = det.process(w, f)
    assert [tr.kind for tr in trs][:2] == ["rest", "motion"]
    assert trs[1].index == 1200 and det.forced_count == 1


def test_truncated_int16_stream_at_rest_is_not_motion():
    """SCALED_IMU: the gyro reads whole mrad/s (mostly 0): the LSB floor keeps the test sane."""
    sim = simulate(rest_scenario(stationary_s=300.0), grade("navigation"), 50.0, 3)
    w = np.trunc(sim.omega_b_rad_s / 1e-3) * 1e-3
    f = np.trunc(sim.f_b_m_s2 / 9.80665e-3) * 9.80665e-3
    det = detector(sim.rate_hz, gyro_lsb_rad_s=1e-3, accel_lsb_m_s2=9.80665e-3)
    assert [tr.kind for tr in det.process(w, f)] == ["rest"]


def test_noise_learnt_at_the_previous_rest_catches_a_slow_push_under_vibration():
    """50 Hz stream, 2 m/s^2 engine vibration at 37.3 Hz aliased to 12.7 Hz (the 0.1 s trapezoid
    barely filters it): a 0.5 m/s^2 braking onset 4 s into a new rest hides from the per-sample
    test. The block-mean test sees it, with the block scatter measured at the previous rest."""
    rate = 50.0
    rng = np.random.default_rng(0)

    def part(n, t0, f0):
        t = t0 + np.arange(n) / rate
        w = (
            [4e-5, 3e-5, -5e-5]
            + rng.standard_normal((n, 3)) * 2e-5
            + np.array([0.05, 0.03, 0.02]) * np.sin(2 * np.pi * 37.3 * t)[:, None]
        )
        f = (
            np.array(f0)
            + rng.standard_normal((n, 3)) * 1e-3
            + np.array([2.0, 1.5, 2.0]) * np.sin(2 * np.pi * 37.3 * t + 1.0)[:, None]
        )
        return t, w, f

    _, w1, f1 = part(6000, 0.0, [0.1, -0.2, -9.8])  # a first rest of 2 min
    _, w2, f2 = part(50, 120.0, [3.0, -0.2, -9.3])  # a jolt
    t3, w3, f3 = part(1000, 121.0, [0.1, -0.2, -9.8])  # the next rest, then braking from 125 s
    f3[:, 0] -= 0.25 * (1 - np.cos(np.pi * np.clip(t3 - 125.0, 0.0, 1.0)))
    det = detector(rate)
    kinds = [tr.kind for tr in det.process(w1, f1) + det.process(w2, f2)]
    assert kinds == ["rest", "motion"]
    trs = det.process(w3, f3)
    assert [tr.kind for tr in trs][:2] == ["rest", "motion"]
    assert 0.0 < t3[trs[1].index - 6050] - 125.0 < 1.0  # indices count from the first sample
    fresh = detector(rate).process(w3, f3)  # no earlier rest: the documented blind spot
    assert [tr.kind for tr in fresh] == ["rest"]


# ----------------------------------------------------------------------------- the array path


@settings(max_examples=40, deadline=None)
@given(
    b=st.sampled_from([4, 5, 25, 37, 250, 2048]),
    k=st.integers(1, 4),
    scale=st.sampled_from([0, 1, 1000, 2**20, 2**30, 2**40, 2**45]),
    offset=st.integers(-(2**51), 2**51),
    ramp=st.booleans(),
    seed=st.integers(0, 2**16),
)
def test_block_moments_many_is_block_moments_bit_for_bit(b, k, scale, offset, ramp, seed):
    rng = np.random.default_rng(seed)
    y = (rng.standard_normal((6, k, b)) * scale).astype(np.int64) + offset
    if ramp:  # a steady trend: large spans, the line fit absorbs most of the variance
        y += np.arange(b) * rng.integers(-(2**30), 2**30, size=(6, k, 1))
    y = np.clip(y, -(2**52) + 1, 2**52 - 1)
    mean, var, var_line = block_moments_many(y)
    for j in range(k):
        m, v, line = block_moments(y[:, j, :])
        assert mean[j].tolist() == m and var[j].tolist() == v  # identical, not merely close
        # the line-fit variance is approximate, within 2^-48 of the block's variance
        np.testing.assert_allclose(var_line[j], line, rtol=0, atol=2.0**-48 * max(v) + 1e-300)
    assert block_moments_many(np.full((6, 1, b), 2**52)) is None  # beyond the exact range


@settings(max_examples=60, deadline=None)
@given(d=st.integers(1, 2**22), seed=st.integers(0, 2**32 - 1))
def test_round_div_rounds_like_python_integer_division(d, seed):
    rng = np.random.default_rng(seed)
    edge = (1 << 52) // d  # where _round_div switches between its two methods
    q = np.concatenate([
        rng.integers(-(2**53) + 1, 2**53, 200),
        rng.integers(-edge - 3, edge + 3, 200),
        np.array([edge - 1, edge, -edge, 1 - edge, 0, 2**53 - 1, 1 - 2**53]),
    ]).astype(np.int64)
    rem = rng.integers(0, d, q.shape[0]).astype(np.int64)
    rem[:3] = [0, d - 1, d // 2]
    got = _round_div(q, rem, d).tolist()
    # truth: Python divides integers with correct rounding
    assert got == [(int(qi) * d + int(ri)) / d for qi, ri in zip(q, rem, strict=True)]


def rests_and_motions(rate: float, seed: int):
    """Three rests of 70 to 150 s (the reference ring of 60 s wraps and is summed afresh), each
    ended by a burst of motion, then 10 s of rest; white noise of a navigation-grade IMU."""
    rng = np.random.default_rng(seed)
    w, f = [], []
    for _ in range(3):
        n, m = int(rate * rng.uniform(70, 150)), int(rate * rng.uniform(0.5, 5))
        w += [rng.standard_normal((n, 3)) * 2e-5 + [4e-5, 3e-5, -5e-5],
              rng.standard_normal((m, 3)) * 0.05]
        f += [rng.standard_normal((n, 3)) * 1e-3 + [0.1, -0.2, -9.8],
              rng.standard_normal((m, 3)) * 0.5 + [0.0, 0.0, -9.8]]
    n = int(10 * rate)  # and a last short rest
    w.append(rng.standard_normal((n, 3)) * 2e-5 + [4e-5, 3e-5, -5e-5])
    f.append(rng.standard_normal((n, 3)) * 1e-3 + [0.1, -0.2, -9.8])
    return np.concatenate(w), np.concatenate(f)


SNAPSHOT = 250  # samples between the reference snapshots of the long stream


@pytest.fixture(scope="module")
def long_stream():
    w, f = rests_and_motions(50.0, 7)
    det = detector(50.0)
    trs, states = [], {}
    for i in range(0, len(w), SNAPSHOT):  # the per-sample path, block by block: the reference
        trs += run_steps(det, w[i:i + SNAPSHOT], f[i:i + SNAPSHOT])
        states[min(i + SNAPSHOT, len(w))] = det.snapshot()
    return w, f, trs, states


@settings(max_examples=8, deadline=None)
@given(cuts=st.lists(st.integers(1, 80), max_size=12))
def test_array_path_matches_the_per_sample_path_over_long_rests(long_stream, cuts):
    w, f, truth, states = long_stream
    assert [tr.kind for tr in truth] == ["rest", "motion"] * 3 + ["rest"]
    det = detector(50.0)
    edges = [0, *sorted({c * SNAPSHOT for c in cuts if c * SNAPSHOT < len(w)}), len(w)]
    trs = []
    for a, b in itertools.pairwise(edges):
        trs += det.process(w[a:b], f[a:b])
        assert det.snapshot() == states[b], b  # the whole state, wherever the batch ends
    assert trs == truth


def short_rests(rate: float, seed: int):
    """Two rests of 30 s (past MIN_BLOCK_TEST_BLOCKS blocks at 50 Hz), a jolt between them."""
    rng = np.random.default_rng(seed)
    n, m = int(30 * rate), int(2 * rate)
    w = np.concatenate([rng.standard_normal((n, 3)) * 2e-5 + [4e-5, 3e-5, -5e-5],
                        rng.standard_normal((m, 3)) * 0.05,
                        rng.standard_normal((n, 3)) * 2e-5 + [4e-5, 3e-5, -5e-5]])
    f = np.concatenate([rng.standard_normal((n, 3)) * 1e-3 + [0.1, -0.2, -9.8],
                        rng.standard_normal((m, 3)) * 0.5 + [0.0, 0.0, -9.8],
                        rng.standard_normal((n, 3)) * 1e-3 + [0.1, -0.2, -9.8]])
    return w, f


@settings(max_examples=20, deadline=None)
@given(
    ops=st.lists(st.tuples(st.sampled_from(["step", "process", "process", "resume", "restart"]),
                           st.integers(1, 1200)), min_size=1, max_size=16),
    faults=st.lists(st.tuples(st.integers(0, 3099), st.sampled_from(["saturate", "clip"])),
                    max_size=4),
    int16=st.booleans(),
)
def test_array_path_matches_the_per_sample_path_with_faults(ops, faults, int16):
    """Any mix of step() and process() calls, with gaps (resume), restarts, saturated or clipped
    samples, int16 or float fields: after every call the whole named state (snapshot) is that of
    the per-sample reference fed the same samples one by one with the same resumes/restarts."""
    w, f = short_rests(50.0, 9)
    lsb = (1e-3, 9.80665e-3) if int16 else (0.0, 0.0)
    if int16:
        w, f = np.trunc(w / lsb[0]) * lsb[0], np.trunc(f / lsb[1]) * lsb[1]
    for at, kind in faults:
        if kind == "saturate":
            w[at, 1] = 32.767
        else:
            f[at, 2] = 400.0
    det, ref = detector(50.0, *lsb), detector(50.0, *lsb)
    i = 0
    for op, k in ops:
        if op in ("resume", "restart"):
            getattr(det, op)()
            getattr(ref, op)()
            continue
        k = 1 if op == "step" else k
        got = (run_steps(det, w[i:i + k], f[i:i + k]) if op == "step"
               else det.process(w[i:i + k], f[i:i + k]))
        assert got == run_steps(ref, w[i:i + k], f[i:i + k])
        assert det.snapshot() == ref.snapshot(), (op, i, k)
        i += k
    trs = det.process(w[i:], f[i:])
    assert trs == run_steps(ref, w[i:], f[i:]) and det.snapshot() == ref.snapshot()


def run_steps_sd(det: StationarityDetector, w: np.ndarray, f: np.ndarray, sd: np.ndarray) -> list:
    out = []
    for wi, fi, si in zip(w.tolist(), f.tolist(), sd.tolist(), strict=True):
        tr = det.step(*wi, *fi, si if any(si) else None)
        if tr is not None:
            out.append(tr)
    return out


@settings(max_examples=20, deadline=None)
@given(
    ops=st.lists(st.tuples(st.sampled_from(["step", "process", "process", "resume"]),
                           st.integers(1, 1200)), min_size=1, max_size=16),
    fills=st.lists(st.tuples(st.integers(0, 3099), st.integers(1, 30), st.floats(1e-7, 1e3)),
                   max_size=40),
)
def test_array_path_matches_the_per_sample_path_with_fills(ops, fills):
    """Samples flagged as fills (the 1-sigma of their errors, from tiny to beyond the clip
    limits): any mix of step() and process() calls leaves the same decisions and snapshot."""
    w, f = short_rests(50.0, 9)
    sd = np.zeros((w.shape[0], 6))
    for at, length, scale in fills:
        sd[at:at + length] = scale * np.array([1e-4, 2e-4, 3e-4, 0.1, 0.2, 0.3])
    det, ref = detector(50.0), detector(50.0)
    i = 0
    for op, k in ops:
        if op == "resume":
            det.resume()
            ref.resume()
            continue
        k = 1 if op == "step" else k
        got = (run_steps_sd(det, w[i:i + k], f[i:i + k], sd[i:i + k]) if op == "step"
               else det.process(w[i:i + k], f[i:i + k], sd[i:i + k]))
        assert got == run_steps_sd(ref, w[i:i + k], f[i:i + k], sd[i:i + k])
        assert det.snapshot() == ref.snapshot(), (op, i, k)
        i += k
    trs = det.process(w[i:], f[i:], sd[i:])
    assert trs == run_steps_sd(ref, w[i:], f[i:], sd[i:]) and det.snapshot() == ref.snapshot()


# ----------------------------------------------------------------------------- the parts


def reference_blocks(rng, n):
    """(n, 6) block means and variances of a rest in trapezoid units (gyro, then accel)."""
    base = np.array([4e9, 3e9, -5e9, 1e11, -2e11, -9.8e12])
    mu = base + rng.standard_normal((n, 6)) * np.array([1e6] * 3 + [1e8] * 3)
    var = rng.uniform(0.5, 2.0, (n, 6)) * np.array([1e12] * 3 + [1e16] * 3)
    return mu, var


@settings(max_examples=40, deadline=None)
@given(
    pre=st.integers(0, 260),
    k=st.integers(1, 120),
    done=st.integers(0, 120),
    trim=st.sampled_from([0, 1, 4]),
    window=st.sampled_from([8, 20, 70]),
    seed=st.integers(0, 2**16),
)
def test_reference_update_many_is_k_updates(pre, k, done, trim, window, seed):
    """RestReference.update_many + apply(done) leave the state of ``done`` scalar updates (the
    reference), report the reference in force during each block, and return the block-test
    weights the last of those updates returned; from any state (pending, ring wrapped or not,
    around the exact recomputation every R commits)."""
    rng = np.random.default_rng(seed)
    noise = NoiseModel(5, 12, 0.0, 0.0)
    mu0, var0 = reference_blocks(rng, pre + k)
    r = mu0[0].tolist()
    scalar = RestReference(trim, window, noise)
    scalar.start(RestStart(r, (2 * var0[0]).tolist(), var0[0].tolist(), noise.floors(r)))
    for j in range(pre):
        scalar.update(mu0[j].tolist(), var0[j].tolist())
    many, before = copy.deepcopy(scalar), scalar.snapshot()
    mu, var = mu0[pre:], var0[pre:]
    com = many.update_many(mu, var)
    done = min(done, k)
    weights = many.apply(com, done)
    want = None
    for j in range(k):
        assert com.r_blk[j].tolist() == scalar.r and com.a_blk[j].tolist() == scalar.a
        got = scalar.update(mu[j].tolist(), var[j].tolist())
        if j < done:
            want = got if got is not None else want
        if j == done - 1:
            assert many.snapshot() == scalar.snapshot()
    assert weights == want
    if done == 0:
        assert many.snapshot() == before


@settings(max_examples=30, deadline=None)
@given(
    k=st.integers(1, 40),
    pre=st.integers(0, 5),
    moves=st.lists(st.integers(0, 44), max_size=3),
    seed=st.integers(0, 2**16),
)
def test_acquisition_skip_many_only_skips_what_update_rejects(k, pre, moves, seed):
    """Acquisition.skip_many: every block it skips is one whose scalar update gives no rest, and
    the settle ring is then the one those updates leave."""
    rng = np.random.default_rng(seed)
    cfg = DetectorConfig.for_rate(50.0, DURATIONS)
    b = cfg.block_len
    noise = NoiseModel(cfg.half_window, b, 0.0, 0.0)
    x = rng.standard_normal((6, pre + k, b)) * 1e6 + np.array([4e9, 3e9, -5e9, 1e11, -2e11, -9.8e12])[
        :, None, None]
    for blk in moves:  # a block of motion somewhere
        x[:, blk % (pre + k), :] += np.linspace(0.0, 3e10, b)
    y = x.astype(np.int64)
    forced = rng.random(pre + k) < 0.05
    scalar = Acquisition(cfg, noise)
    for j in range(pre):
        scalar.update(*block_moments(y[:, j, :]), bool(forced[j]), j * b)
    many = copy.deepcopy(scalar)
    mean, var, var_line = block_moments_many(y[:, pre:, :])
    done = many.skip_many(y[:, pre:, :], mean, var, var_line, forced[pre:], pre * b)
    for j in range(pre, pre + done):
        assert scalar.update(*block_moments(y[:, j, :]), bool(forced[j]), j * b) is None
    assert many.snapshot() == scalar.snapshot()


def grazing(det, w, f, push):
    """The smallest push (m/s^2) that the per-sample path calls motion, to 1e-7 relative."""
    def moves(x):
        ref = copy.deepcopy(det)
        return any(tr.kind == "motion" for tr in run_steps(ref, w, f + x * push))
    lo, hi = 0.0, 1.0
    assert not moves(lo) and moves(hi)
    while hi - lo > 1e-7 * hi:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if moves(mid) else (mid, hi)
    return lo, hi


@pytest.mark.parametrize("at, pattern, by_block_test", [
    (3300, [1.0], True),  # one sample: its share of the block mean is what trips first
    (3406, [1.0, -1.0], False),  # a doublet leaves the block means alone: the per-sample test
    (4150, [1.0] * 12, True),  # sustained offsets
    (5562, [1.0] * 40, True),
])
def test_decisions_at_the_threshold_agree_bit_for_bit(long_stream, at, pattern, by_block_test):
    """A push just below and just above the size that trips a test, 60+ s into a rest (the
    reference ring full, refined every block): whether it is motion depends on the last bits of
    the statistic and of the reference in force, and both paths must still agree."""
    w, f, _, _ = long_stream
    w, f = w[:at + 200], f[:at + 200]
    det = detector(50.0)
    run_steps(det, w[:at], f[:at])
    assert det.state == "rest" and len(det.reference.ring) == det.cfg.reference_blocks
    push = np.zeros((200, 3))
    push[:len(pattern), 0] = pattern
    lo, hi = grazing(det, w[at:], f[at:], push)
    for x, motion in ((lo, False), (hi, True)):
        fx = f.copy()
        fx[at:] += x * push
        trs = detector(50.0).process(w, fx)
        assert ("motion" in [tr.kind for tr in trs[1:]]) == motion
        assert trs == run_steps(detector(50.0), w, fx)
    # which test decided: the block test reports the last sample of a block
    index = trs[1].index - det.snapshot()["first_valid"] + 1
    assert (index % det.cfg.block_len == 0) == by_block_test


def test_array_path_beyond_the_exact_range_falls_back_to_block_by_block():
    """1 kHz, 0.3 s window (M = 150), 200 m/s^2 of specific force: the trapezoid sums pass
    2^52, where the array path's moments are no longer exact; results stay identical."""
    rate, n = 1000.0, 12_000
    rng = np.random.default_rng(3)
    w = rng.standard_normal((n, 3)) * 2e-5
    f = rng.standard_normal((n, 3)) * 1e-3 + [0.0, 0.0, -200.0]
    f[9000:9100, 0] += 3.0  # a push
    det = detector(rate, window_s=0.3)
    y = LowPass(det.cfg.half_window).run(quantize(w, f)[0])
    b = det.cfg.block_len
    assert block_moments_many(y[:, 1000:1000 + 4 * b].reshape(6, 4, b)) is None
    trs = det.process(w, f)
    ref = detector(rate, window_s=0.3)
    assert trs == run_steps(ref, w, f)
    assert [tr.kind for tr in trs] == ["rest", "motion", "rest"]
    assert det.snapshot() == ref.snapshot()
