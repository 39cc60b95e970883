"""The compiled block sums (companion/detect/_kernel.c) against their numpy reference in stats.py.

Truth: stats._block_sums_numpy, whose moments tests/test_stationarity.py holds against the
per-block exact arithmetic; here the kernel must give the same integers (so the same moments,
bit for bit), the same refusal beyond the exact range, and the same whole replay.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from companion.config import load_config
from companion.detect import stats
from companion.replay import replay_log
from companion.wire import reader

ROOT = Path(__file__).resolve().parent.parent
needs_kernel = pytest.mark.skipif(
    not stats.KERNEL.available, reason="the compiled kernel is not built (no C compiler at install)"
)


def _same(a, b) -> None:
    if a is None or b is None:
        assert a is None and b is None
        return
    for x, y in zip(a, b, strict=True):
        if x is None or y is None:
            assert x is None and y is None
            continue
        assert x.dtype == y.dtype and x.shape == y.shape
        assert np.array_equal(x, y)


@needs_kernel
@settings(max_examples=300, deadline=None)
@given(
    k=st.integers(0, 6),
    b=st.integers(1, 80),
    offset=st.integers(0, 7),
    bits=st.integers(0, 54),
    level=st.integers(-(2**53), 2**53),
    line=st.booleans(),
    seed=st.integers(0, 2**32 - 1),
)
def test_block_sums_equal_the_numpy_reference(k, b, offset, bits, level, line, seed):
    """Strided views like the detector's (6, K, b) slices of a (6, n) batch; noise of every width
    about levels up to and beyond the exact range 2^52."""
    rng = np.random.default_rng(seed)
    n = offset + k * b + 3
    spread = 1 << bits
    y = np.clip(level + rng.integers(-spread, spread + 1, size=(6, n)), -(2**62), 2**62).astype(np.int64)
    y3 = y[:, offset : offset + k * b].reshape(6, k, b)
    _same(stats._block_sums_kernel(y3, line), stats._block_sums_numpy(y3, line))


@needs_kernel
@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(k=st.integers(1, 5), b=st.integers(2, 64), seed=st.integers(0, 2**32 - 1), line=st.booleans())
def test_block_moments_many_is_bit_for_bit_the_same(restore_detect_kernel, k, b, seed, line):
    rng = np.random.default_rng(seed)
    w = rng.normal(0.0, 1e-4, size=(k * b, 3)) + rng.normal(0, 1e-3, 3)
    f = rng.normal(0.0, 1e-3, size=(k * b, 3)) + np.array([0.0, 0.0, -9.81])
    q, _ = stats.quantize(w, f)
    y3 = q.reshape(6, k, b)
    stats.KERNEL.use(True)
    got = stats._moments_many(y3, line)
    stats.KERNEL.use(False)
    want = stats._moments_many(y3, line)
    _same(tuple(got), tuple(want))


@needs_kernel
def test_the_kernel_refuses_what_is_not_an_int64_block_array():
    with pytest.raises(ValueError):
        stats.KERNEL.module.block_sums(np.zeros((6, 2, 4)), True)  # float64
    with pytest.raises(ValueError):
        stats.KERNEL.module.block_sums(np.zeros((6, 8), dtype=np.int64), True)  # 2-D


@pytest.mark.skipif(not (stats.KERNEL.available and reader.kernel_available()), reason="kernels not built")
def test_a_whole_replay_is_the_same_with_the_kernels_and_without(restore_detect_kernel):
    cfg = load_config(ROOT / "configs" / "sample.toml")
    log = ROOT / "sitl_replay" / "data" / "sample_nav.tlog"
    prev = reader.use_kernel(True)
    try:
        stats.KERNEL.use(True)
        fast = replay_log(log, cfg)
        reader.use_kernel(False)
        stats.KERNEL.use(False)
        ref = replay_log(log, cfg)
    finally:
        reader.use_kernel(prev)
    assert len(fast.fixes) == len(ref.fixes) == 1
    # repr: equal NaNs compare equal as text
    def fixes(result) -> str:
        return repr([dataclasses.asdict(f) for f in result.fixes])

    assert fixes(fast) == fixes(ref)
    assert repr(fast.summary) == repr(ref.summary)


@needs_kernel
@pytest.mark.parametrize("value", [2**52 - 1, 2**52, -(2**52) + 1, -(2**52)])
def test_the_exact_range_ends_where_the_reference_says(value):
    """|y| >= 2^52 anywhere: both refuse the batch (None); just inside, both compute."""
    y3 = np.zeros((6, 3, 8), dtype=np.int64)
    y3[4, 2, 5] = value
    want = stats._block_sums_numpy(y3, True)
    assert (want is None) == (abs(value) >= 2**52)
    _same(stats._block_sums_kernel(y3, True), want)


def test_a_stale_build_counts_as_not_built(monkeypatch):
    """A .so built before its .c gained a function must not be called (AttributeError mid-replay):
    the Kernel treats it as absent, so the numpy reference runs; the environment switch too."""
    from companion._kernels import ENV, Kernel

    assert not Kernel("companion.detect._kernel", ("block_sums", "no_such_function")).available
    assert not Kernel("companion.no_such_kernel", ()).on
    if stats.KERNEL.available:
        monkeypatch.setenv(ENV, "numpy")
        k = Kernel("companion.detect._kernel", ("block_sums", "trapezoid"))
        assert k.available and not k.on
