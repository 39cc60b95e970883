"""The compiled trapezoid low-pass (companion/detect/_kernel.c) against its references.

Truth: stats._trapezoid_numpy (the kernel must give the same integers, bit for bit, int64
wrap-around included), LowPass.step in plain Python integers and a direct convolution with the
trapezoid's taps (independent of both running-sum forms), and the detector's decisions and
whole state (snapshot) with the kernels on and off, near the motion threshold.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from companion.detect import stats
from companion.detect.parts import DetectorConfig, LowPass
from companion.detect.stationarity import StationarityDetector
from companion.settings import DetectorSettings

needs_kernel = pytest.mark.skipif(
    not stats.KERNEL.available, reason="the compiled kernel is not built (no C compiler at install)"
)
KERNEL = stats.KERNEL.module


def _kernel_trapezoid(v, hist, state):
    out = np.full((6, v.shape[1]), 7, np.int64)
    return out, np.frombuffer(KERNEL.trapezoid(v, hist, state, out), np.int64)


@needs_kernel
def test_the_kernel_refuses_wrong_dtypes_and_shapes():
    v, h, s = np.zeros((6, 9), np.int64), np.zeros((6, 4), np.int64), np.zeros(12, np.int64)
    t = np.zeros((6, 9), np.int64)
    for args in [(v.astype(np.float64), h, s, t), (v[:5], h, s, t), (v, h[:, :3], s, t),  # 2M odd
                 (v, h, s[:11], t), (v, h.astype(np.int32), s, t), (v, h, s, t[:, :8].copy()),
                 (v, h, s, t.astype(np.float64))]:
        with pytest.raises(ValueError):
            KERNEL.trapezoid(*args)
    with pytest.raises(BufferError):
        KERNEL.trapezoid(v, h, s, bytes(8 * 54))  # read-only
    with pytest.raises(ValueError):
        KERNEL.trapezoid(v, h, s, np.zeros((9, 6), np.int64).T)  # not C-contiguous


@needs_kernel
@settings(max_examples=300, deadline=None)
@given(m=st.integers(1, 40), n=st.integers(0, 150), bits=st.integers(0, 40),
       seed=st.integers(0, 2**32 - 1))
def test_trapezoid_equals_the_numpy_reference(m, n, bits, seed):
    rng = np.random.default_rng(seed)
    spread = 1 << bits
    v = rng.integers(-spread, spread + 1, size=(n + 3, 6)).T[:, 1:n + 1]  # a strided view
    hist = rng.integers(-spread, spread + 1, size=(6, 2 * m))
    state = rng.integers(-(2**50), 2**50, size=12)
    t, s = _kernel_trapezoid(v, hist, state)
    want_t, want_s = stats._trapezoid_numpy(v, hist, state)
    assert np.array_equal(t, want_t)
    assert np.array_equal(s, want_s)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(m=st.integers(1, 12), cuts=st.lists(st.integers(0, 40), min_size=1, max_size=5),
       seed=st.integers(0, 2**32 - 1), kernel=st.booleans())
def test_lowpass_run_is_the_convolution_and_step(restore_detect_kernel, m, cuts, seed, kernel):
    """Batches of any size (shorter and longer than the window): the trapezoid sum of the inputs
    (a direct convolution with taps 1 .. M .. 1 from zeros), and step()'s state afterwards."""
    if kernel and not stats.KERNEL.available:
        pytest.skip("the compiled kernel is not built")
    stats.KERNEL.use(kernel)
    rng = np.random.default_rng(seed)
    x = rng.integers(-(2**38), 2**38, size=(6, sum(cuts)))
    taps = stats.trapezoid_weights(m).astype(np.int64)
    want = np.array([np.convolve(row, taps)[:len(row)] if row else [] for row in x.tolist()],
                    dtype=np.int64).reshape(6, -1)
    run, ref = LowPass(m), LowPass(m)
    got, at = [], 0
    for c in cuts:
        got.append(run.run(x[:, at:at + c]))
        at += c
    for k in range(x.shape[1]):
        ref.step(*x[:, k].tolist())
    assert np.array_equal(np.concatenate(got, axis=1), want)
    assert run.snapshot() == ref.snapshot()


@needs_kernel
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**32 - 1), level=st.floats(0.15, 1.2), lsb=st.booleans())
def test_the_detector_decides_the_same_with_the_kernels_and_without(restore_detect_kernel, seed, level, lsb):
    """Rest, then three steps of specific force whose sizes straddle the motion threshold (at
    level 0.2 none of 30 seeds ended the rest, at 0.6 all did), plus a reading at saturation:
    the same transitions and the same whole state."""
    rng = np.random.default_rng(seed)
    cfg = DetectorConfig.for_rate(100.0, DetectorSettings(), gyro_lsb_rad_s=1e-3 if lsb else 0.0,
                                  accel_lsb_m_s2=1e-2 if lsb else 0.0)
    n = 3000
    w = rng.normal(0.0, 1e-4, size=(n, 3))
    f = rng.normal(0.0, 1e-3, size=(n, 3)) + np.array([0.0, 0.0, -9.81])
    step_at = rng.integers(1500, n - 100, size=3)
    for k in step_at:
        f[k:, rng.integers(0, 3)] += level * 3e-3 * rng.choice([-1.0, 1.0])
    if lsb:
        w[rng.integers(0, n), 0] = 40.0  # saturates the 1e-3 rad/s LSB field
    runs = []
    for on in (True, False):
        stats.KERNEL.use(on)
        det = StationarityDetector(cfg)
        trs = []
        for a, b in ((0, 777), (777, 2100), (2100, n)):
            trs += det.process(w[a:b], f[a:b])
        runs.append((trs, det.snapshot()))
    assert runs[0][0] == runs[1][0]
    assert runs[0][1] == runs[1][1]
