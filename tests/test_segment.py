"""Segment statistics: the Tukey mean, vibration leakage, calibration of the batch-means sigma."""

import itertools
import math

import numpy as np
import pytest
from helpers_compare import assert_ulps_close
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.nav.constants import EARTH_RATE_RAD_S
from companion.solve.segment import PiecewiseStats, SegmentStats, hann, rising_taper
from sitl_replay.imu import gauss_markov


def tukey_weights(n: int, taper: int) -> np.ndarray:
    """The full weight vector written out independently: cosine edges of `taper` samples."""
    j = np.arange(n)
    edge = lambda k: np.where(k < taper, 0.5 * (1 - np.cos(np.pi * (k + 0.5) / max(taper, 1))), 1.0)  # noqa: E731
    return edge(j) * edge(n - 1 - j)


def feed(stats: SegmentStats, t, x, cuts=()) -> None:
    edges = [0, *sorted(c for c in cuts if 0 < c < len(t)), len(t)]
    for a, b in itertools.pairwise(edges):
        stats.add(t[a:b], x[a:b, :3], x[a:b, 3:])


def test_windows_are_what_the_docstrings_say():
    assert rising_taper(8).sum() == pytest.approx(4.0)  # sums to L/2
    h = hann(20)
    np.testing.assert_allclose(h[:10] + h[10:], 1.0, rtol=0, atol=1e-15)  # humps overlap-add to 1
    assert h.sum() == pytest.approx(10.0)


@settings(max_examples=40, deadline=None)
@given(
    n=st.integers(2, 700),
    taper=st.integers(0, 120),
    block=st.integers(2, 60),
    cuts=st.lists(st.integers(1, 699), max_size=8),
    seed=st.integers(0, 2**16),
)
def test_tukey_mean_matches_closed_form_for_any_split(n, taper, block, cuts, seed):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 0.01
    x = rng.standard_normal((n, 6)) * [1e-5, 2e-5, 3e-5, 0.01, 0.02, 0.03] + [
        7e-5,
        0,
        -5e-5,
        0.1,
        0.2,
        -9.8,
    ]
    whole = SegmentStats(taper, block, sample_period_s=0.01, max_blocks=16, min_blocks=4)
    feed(whole, t, x)
    split = SegmentStats(taper, block, sample_period_s=0.01, max_blocks=16, min_blocks=4)
    feed(split, t, x, cuts)
    a, b = whole.summary(), split.summary()
    w = tukey_weights(n, taper)
    expected = (w[:, None] * x).sum(axis=0) / w.sum()
    np.testing.assert_allclose(
        np.concatenate([a.omega_b_rad_s, a.f_b_m_s2]), expected, rtol=1e-12, atol=1e-18
    )
    assert a.variance_factor == pytest.approx((w**2).sum() / w.sum() ** 2, rel=1e-12)
    # the same, whatever the split (to the few ulps a sum cut elsewhere may round differently)
    for name, fa, fb in zip(a._fields, a, b, strict=True):
        assert_ulps_close(fa, fb, what=name)
    assert (a.t_start_s, a.t_end_s, a.samples) == (t[0], t[-1], n)


def test_vibration_does_not_leak_into_the_tapered_mean():
    """0.05 rad/s at 37.3 Hz and 2 m/s^2 at 50 Hz, windows of non-integer periods, random phases."""
    rate = 1000.0
    rng = np.random.default_rng(7)
    tukey_leak, plain_leak = [], []
    for _ in range(12):
        n = int(rng.uniform(30.0, 60.0) * rate)
        n += 7 if (n / rate * 50.0) % 1 == 0 or (n / rate * 37.3) % 1 == 0 else 0
        t = np.arange(n) / rate
        ph = rng.uniform(0, 2 * np.pi, 6)
        w = 0.05 * np.sin(2 * np.pi * 37.3 * t[:, None] + ph[:3])
        f = 2.0 * np.sin(2 * np.pi * 50.0 * t[:, None] + ph[3:])
        assert (n / rate * 37.3) % 1 != 0 and (n / rate * 50.0) % 1 != 0
        stats = SegmentStats(round(rate), round(2 * rate), sample_period_s=1 / rate)
        stats.add(t, w, f)
        s = stats.summary()
        tukey_leak.append(np.abs(s.omega_b_rad_s).max() / EARTH_RATE_RAD_S)
        plain_leak.append(np.abs(w.mean(axis=0)).max() / EARTH_RATE_RAD_S)
        assert np.abs(s.f_b_m_s2).max() < 1e-6  # 0.1 ug: far below a navigation accelerometer
    assert max(tukey_leak) < 1e-3
    assert np.median(plain_leak) > 1e-2  # the plain mean leaks percents of the Earth rate
    assert np.median(plain_leak) > 100 * max(tukey_leak)


def _calibration(
    gm_sigma: float,
    gm_tau_s: float,
    seeds: int = 150,
    rate: float = 10.0,
    duration_s: float = 240.0,
) -> tuple[float, float]:
    """(reported sigma / scatter of the means, the same for a white-noise estimator)."""
    n = int(duration_s * rate)
    t = np.arange(n) / rate
    a = math.exp(-1.0 / (rate * gm_tau_s))
    means, reported, naive = [], [], []
    for seed in range(seeds):
        rng = np.random.default_rng(seed)
        x = rng.standard_normal((n, 6))
        if gm_sigma:
            innov = rng.standard_normal((n, 6)) * gm_sigma * math.sqrt(1 - a * a)
            x += gauss_markov(innov, np.full(6, a), rng.standard_normal(6) * gm_sigma)
        stats = SegmentStats(round(rate), round(2 * rate), sample_period_s=1 / rate)
        stats.add(t, x[:, :3], x[:, 3:])
        s = stats.summary()
        assert s.noise_model == "batch means" and s.blocks >= 32  # merged at least once
        means.append(np.concatenate([s.omega_b_rad_s, s.f_b_m_s2]))
        reported.append(np.concatenate([np.diag(s.cov_omega_rad2_s2), np.diag(s.cov_f_m2_s4)]))
        naive.append(x.var(axis=0) * s.variance_factor)
    scatter = np.std(np.asarray(means), axis=0, ddof=1)  # truth: 6 x seeds independent means
    ratio = math.sqrt(np.mean(np.asarray(reported) / scatter**2))
    naive_ratio = math.sqrt(np.mean(np.asarray(naive) / scatter**2))
    return ratio, naive_ratio


def test_batch_means_sigma_is_calibrated_for_white_noise():
    ratio, naive = _calibration(0.0, 1.0)
    assert ratio == pytest.approx(1.0, abs=0.15)
    assert naive == pytest.approx(1.0, abs=0.15)  # white noise: the simple formula is right too


@pytest.mark.parametrize("gm_sigma, gm_tau_s", [(1.0, 0.5), (2.0, 1.0)])
def test_batch_means_sigma_is_calibrated_for_gauss_markov_noise(gm_sigma, gm_tau_s):
    """Correlation times up to a quarter of a block (here 4 s): the documented assumption."""
    ratio, naive = _calibration(gm_sigma, gm_tau_s)
    assert ratio == pytest.approx(1.0, abs=0.15)
    assert naive < 0.6  # ignoring the correlation would claim far too small an uncertainty


def test_vibration_does_not_inflate_the_reported_sigma():
    rate, n = 200.0, 24000
    rng = np.random.default_rng(3)
    t = np.arange(n) / rate
    noise = rng.standard_normal((n, 6)) * 1e-3
    vib = np.sin(2 * np.pi * 37.3 * t[:, None] + rng.uniform(0, 6, 6)) * 0.05
    sigmas = []
    for x in (noise, noise + vib):
        stats = SegmentStats(round(rate), round(2 * rate), sample_period_s=1 / rate)
        stats.add(t, x[:, :3], x[:, 3:])
        sigmas.append(np.sqrt(np.diag(stats.summary().cov_omega_rad2_s2)))
    # a vibration 50x the noise changes the sigma by well under its own estimation scatter
    np.testing.assert_allclose(sigmas[1], sigmas[0], rtol=0.1)


def test_memory_stays_bounded_over_a_long_segment():
    rate = 100.0
    stats = SegmentStats(100, 200, sample_period_s=0.01, max_blocks=16, min_blocks=4)
    rng = np.random.default_rng(0)
    sizes = []
    for k in range(400):  # 400 * 1000 samples = 67 min at 100 Hz
        t = (k * 1000 + np.arange(1000)) / rate
        x = rng.standard_normal((1000, 6))
        stats.add(t, x[:, :3], x[:, 3:])
        sizes.append((stats._buf.shape[0], len(stats._complete)))
    assert max(b for b, _ in sizes) <= 100 + 2 * 200 + 1000
    assert max(c for _, c in sizes) < 16
    s = stats.summary()
    assert s.samples == 400_000 and s.block_s > 100.0  # blocks grew with the segment


def test_short_segment_uses_the_conservative_white_formula():
    rng = np.random.default_rng(1)
    x = rng.standard_normal((300, 6))
    stats = SegmentStats(10, 100, sample_period_s=0.01)
    stats.add(np.arange(300) * 0.01, x[:, :3], x[:, 3:])
    s = stats.summary()
    assert s.noise_model == "white (short segment)" and s.blocks == 0
    expected = x.reshape(3, 100, 6).var(axis=1).mean(axis=0)[:3] * s.variance_factor
    np.testing.assert_allclose(np.diag(s.cov_omega_rad2_s2), expected, rtol=1e-12)


def test_bad_input_is_a_clear_error():
    with pytest.raises(ValueError, match="empty"):
        SegmentStats(10, 10, sample_period_s=0.01).summary()
    with pytest.raises(ValueError, match="block_len"):
        SegmentStats(10, 1, sample_period_s=0.01)
    with pytest.raises(ValueError, match="max_blocks"):
        SegmentStats(10, 10, sample_period_s=0.01, max_blocks=7)
    with pytest.raises(ValueError, match=r"omega \(n, 3\)"):
        SegmentStats(10, 10, sample_period_s=0.01).add(
            np.zeros(3), np.zeros((3, 2)), np.zeros((3, 3))
        )


def direct_batch_means(x: np.ndarray, hop: int, max_blocks: int) -> tuple[np.ndarray, int]:
    """The module docstring's batch means written out sample by sample: Hann humps of 2 hop
    samples every hop samples, g of them per block, neighbours merged when max_blocks are full."""
    h = hann(2 * hop)
    blocks, group, open_sum, count = [], 1, np.zeros(6), 0
    for j in range(1, x.shape[0] // hop):
        open_sum = open_sum + h @ x[(j - 1) * hop:(j + 1) * hop]
        count += 1
        if count == group:
            blocks.append(open_sum / (group * h.sum()))
            open_sum, count = np.zeros(6), 0
            if len(blocks) >= max_blocks:
                blocks = [0.5 * (blocks[i] + blocks[i + 1]) for i in range(0, len(blocks), 2)]
                group *= 2
    return np.array(blocks), group


@settings(max_examples=12, deadline=None)
@given(
    n=st.integers(200, 4000),
    hop=st.integers(2, 40),
    taper=st.integers(0, 300),
    max_blocks=st.sampled_from([4, 8, 16]),
    cuts=st.lists(st.integers(1, 3999), max_size=30),
    singles=st.integers(0, 300),
    seed=st.integers(0, 2**16),
)
def test_long_segment_is_identical_for_any_split(n, hop, taper, max_blocks, cuts, singles, seed):
    """Many hops per add (the replay) against few, and stretches of one-sample adds (live);
    the block means match a direct computation, and the covariance its documented formula."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 0.01
    x = rng.standard_normal((n, 6)) * [1e-5, 2e-5, 3e-5, 0.01, 0.02, 0.03] + [7e-5, 0, -5e-5,
                                                                               0.1, 0.2, -9.8]
    kw = dict(sample_period_s=0.01, max_blocks=max_blocks, min_blocks=2)
    whole = SegmentStats(taper, hop, **kw)
    feed(whole, t, x)
    split = SegmentStats(taper, hop, **kw)
    start = int(rng.integers(0, n))
    feed(split, t, x, [*cuts, *range(start, min(n, start + singles))])
    a, b = whole.summary(), split.summary()
    for name, fa, fb in zip(a._fields, a, b, strict=True):
        assert_ulps_close(fa, fb, what=name)
    means, group = direct_batch_means(x - x[0], hop, max_blocks)
    assert a.blocks == (len(means) if len(means) >= 2 else 0)
    if a.blocks:
        np.testing.assert_allclose(np.asarray(whole._complete), means, rtol=1e-9, atol=1e-15)
        d = means - means.mean(axis=0)
        scatter = d.T @ d / (len(means) - 1)
        u1, u2 = group * hop, (group - 0.25) * hop  # sum u, sum u^2 (module docstring)
        nu = len(means) - 1  # Student's t: the scatter's degrees of freedom (segment.student_inflation)
        cov = scatter * u1 * u1 / u2 * a.variance_factor * (nu / (nu - 2) if nu > 2 else math.inf)
        np.testing.assert_allclose(a.cov_omega_rad2_s2, cov[:3, :3], rtol=1e-9, atol=1e-30)
        np.testing.assert_allclose(a.cov_f_m2_s4, cov[3:, 3:], rtol=1e-9, atol=1e-30)
        assert a.block_s == pytest.approx(group * hop * 0.01)


def test_a_rest_cut_into_many_pieces_keeps_its_mean_and_an_honest_sigma():
    """Vibration 50x the noise, the stream cut by 40 outages into one long and many short
    pieces: the joined mean keeps the vibration out (each piece tapered at its own ends) and the
    joined sigma is what the same samples give as one segment, not 100x it."""
    rate, n = 200.0, 60000
    rng = np.random.default_rng(5)
    t = np.arange(n) / rate
    x = rng.standard_normal((n, 6)) * 1e-3
    x += np.sin(2 * np.pi * 37.3 * t[:, None] + rng.uniform(0, 6, 6)) * 0.05
    whole = SegmentStats(round(rate), round(2 * rate), sample_period_s=1 / rate)
    whole.add(t, x[:, :3], x[:, 3:])
    pieces = PiecewiseStats(lambda: SegmentStats(round(rate), round(2 * rate), sample_period_s=1 / rate))
    cuts = [0, 30000, *range(30000 + 300, n, 750), n]
    for a, b in itertools.pairwise(cuts):
        pieces.add(t[a:b], x[a:b, :3], x[a:b, 3:])
        pieces.split()
    one, joined = whole.summary(), pieces.summary()
    assert joined.samples == n and "pieces" in joined.noise_model
    sigma = np.sqrt(np.diag(one.cov_omega_rad2_s2))
    np.testing.assert_allclose(np.sqrt(np.diag(joined.cov_omega_rad2_s2)), sigma, rtol=0.35)
    assert np.abs(joined.omega_b_rad_s - one.omega_b_rad_s).max() < 3 * sigma.max()


def test_outage_statistic_is_chi_square_with_six_degrees_at_rest_and_large_after_a_move():
    """No motion during the outage: the Hann mean of the n samples after it, against the rest's
    mean before, is chi-square with 6 degrees of freedom (mean 6, variance 12) when both carry the
    errors their covariances say. A turn of 1 deg during the silence is far beyond it."""
    from companion.solve.segment import SegmentSummary, outage_statistic

    rng = np.random.default_rng(21)
    w0 = np.array([4e-5, -2e-5, -5e-5])
    f0 = np.array([0.2, -0.1, -9.8])
    samples, n_after = 20000, 400
    s_w, s_f = (3e-6) ** 2 * np.eye(3), (2e-3) ** 2 * np.eye(3)  # per-sample (white) covariances
    factor = 1.0 / samples  # an equally weighted mean's
    stats = []
    for _ in range(400):
        mean_w, mean_f = rng.multivariate_normal(w0, s_w * factor), rng.multivariate_normal(f0, s_f * factor)
        pre = SegmentSummary(mean_w, mean_f, s_w * factor, s_f * factor, 0.0, 200.0, samples, 40, 5.0,
                             "batch means", factor, 1.0)
        w = rng.multivariate_normal(w0, s_w, size=n_after)
        f = rng.multivariate_normal(f0, s_f, size=n_after)
        stats.append(outage_statistic(pre, w, f))
    stats = np.array(stats)
    assert stats.mean() == pytest.approx(6.0, rel=0.1)
    assert stats.var() == pytest.approx(12.0, rel=0.3)
    turned = dcm_turn(math.radians(1.0))
    assert outage_statistic(pre, w @ turned.T, f @ turned.T) > 100.0
    assert outage_statistic(pre, w[:1], f[:1]) == math.inf  # one sample cannot say


def dcm_turn(angle_rad):
    """Rotation about the body z axis (a heading change)."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def test_outage_statistic_of_noiseless_readings_is_bounded_by_their_float32_resolution():
    """Noiseless inputs (a zero covariance): the readings' float32 resolution, |x| 2^-24, is the
    noise floor, so means one resolution apart on every axis score 1 each (6 in all: no motion),
    and an exact zero reading has a floor of 1e-30 (a difference of 1e-15 scores 1 too)."""
    from companion.solve.segment import SegmentSummary, outage_statistic

    w0, f0 = np.array([0.0, 3e-5, -5e-5]), np.array([0.2, -0.1, -9.8])
    zero = np.zeros((3, 3))
    pre = SegmentSummary(w0, f0, zero, zero, 0.0, 100.0, 10000, 40, 2.5, "batch means", 1e-4, 1.0)
    step_w = np.where(w0 == 0.0, 1e-15, np.abs(w0) * 2.0**-24)
    step_f = np.abs(f0) * 2.0**-24
    after_w, after_f = np.tile(w0 + step_w, (50, 1)), np.tile(f0 + step_f, (50, 1))
    assert outage_statistic(pre, after_w, after_f) == pytest.approx(6.0, rel=1e-6)
    # a hundred resolutions on one axis: far beyond
    assert outage_statistic(pre, after_w, np.tile(f0 + np.array([0, 0, 100 * step_f[2]]), (50, 1))) > 1e3


def _pieces(rate_hz, lengths, seed):
    """A white-noise rest cut into pieces of these lengths (samples): (PiecewiseStats, t)."""
    n = sum(lengths)
    rng = np.random.default_rng(seed)
    t = np.arange(n) / rate_hz
    x = rng.standard_normal((n, 6)) * 1e-3
    pieces = PiecewiseStats(lambda: SegmentStats(round(rate_hz), round(2 * rate_hz),
                                                 sample_period_s=1 / rate_hz))
    for a, b in itertools.pairwise(np.cumsum([0, *lengths])):
        pieces.add(t[a:b], x[a:b, :3], x[a:b, 3:])
        pieces.split()
    return pieces, t


@pytest.mark.parametrize("lengths", [(4000, 5), (5, 4000), (3, 4000, 3)])
def test_a_piece_of_a_few_samples_still_counts_its_samples_and_its_time(lengths):
    """A piece of 3 or 5 samples weighs ~1e-6 in the joined mean (both tapers at once), but it
    carries weight all the same: the joined rest holds every sample added and runs from the
    first sample's time to the last's."""
    pieces, t = _pieces(100.0, lengths, 3)
    assert all(0 < p.summary().weight_sum < 1 for p in pieces.pieces if 0 < p.n < 10)
    joined = pieces.summary()
    assert joined.samples == t.shape[0]
    assert (joined.t_start_s, joined.t_end_s) == (t[0], t[-1])


def test_pieces_pool_their_block_scatter_with_the_sum_of_their_degrees_of_freedom():
    """Two pieces with K1 and K2 block means: the pooled covariance has nu = (K1 - 1) + (K2 - 1)
    degrees of freedom (the pooled variance sum((K_i - 1) S_i) / nu, each scatter divided by its
    expectation for white noise, (K_i - 1)(1 - 2 rho / K_i), rho = 1/6 for blocks of one hump:
    neighbours share a half-ramp), reported as nu + 1 blocks, and its Student factor
    nu / (nu - 2) (student_inflation) is that of nu."""
    pieces, _ = _pieces(100.0, (3000, 4400), 4)
    own = [p.summary() for p in pieces.pieces if p.n]
    k = [q.blocks for q in own]
    assert len(own) == 2 and min(k) >= 8 and k[0] != k[1]
    joined = pieces.summary()
    nu = (k[0] - 1) + (k[1] - 1)
    assert joined.blocks == nu + 1
    # each piece's scatter without its own factors (its cov = S_i x variance_factor_i x t_(K_i - 1))
    s = [q.cov_omega_rad2_s2 / (q.variance_factor * (ki - 1) / (ki - 3))
         for q, ki in zip(own, k, strict=True)]
    pooled = ((k[0] - 1) * s[0] + (k[1] - 1) * s[1]) / sum((ki - 1) * (1 - 1 / (3 * ki)) for ki in k)
    w = np.array([q.weight_sum for q in own])
    factor = sum(q.variance_factor * wi**2 for q, wi in zip(own, w, strict=True)) / w.sum() ** 2
    np.testing.assert_allclose(joined.cov_omega_rad2_s2, pooled * factor * nu / (nu - 2), rtol=1e-9)


def test_two_samples_after_an_outage_are_a_plain_mean_with_half_the_per_sample_covariance():
    """n = 2: the Hann weights are (1/2, 1/2), so the samples after are their plain mean, of
    covariance S_eff / 2 (S_eff = cov / variance_factor, the rest's per-sample long-run covariance);
    the statistic is d^T (C + S_eff / 2)^-1 d for gyro and specific force, added: finite."""
    from companion.solve.segment import SegmentSummary, outage_statistic

    factor = 1.0 / 20000
    s_w, s_f = (3e-6) ** 2 * np.eye(3), (2e-3) ** 2 * np.eye(3)
    w0, f0 = np.array([4e-5, -2e-5, -5e-5]), np.array([0.2, -0.1, -9.8])
    pre = SegmentSummary(w0, f0, s_w * factor, s_f * factor, 0.0, 200.0, 20000, 40, 5.0,
                         "batch means", factor, 1.0)
    w = w0 + np.array([[3e-6, -1e-6, 2e-6], [1e-6, 1e-6, -4e-6]])
    f = f0 + np.array([[1e-3, 2e-3, -1e-3], [-3e-3, 0.0, 1e-3]])
    want = 0.0
    for d, c, s in ((w.mean(axis=0) - w0, s_w * factor, s_w), (f.mean(axis=0) - f0, s_f * factor, s_f)):
        want += d @ np.linalg.solve(c + s / 2, d)
    assert outage_statistic(pre, w, f) == pytest.approx(want, rel=1e-6)
