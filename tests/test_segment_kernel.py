"""The compiled per-hop sums of the segment statistics (companion/solve/_kernel.c) against their
references.

Truth: segment._hop_sums_numpy (the kernel promises the same floats, bit for bit), a plain Python
loop adding each hop's rows in order (the order both promise), and whole SegmentStats summaries
with the kernel on and off for any split of the samples.
"""

from __future__ import annotations

import shutil
import sysconfig

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from companion.solve import segment
from companion.solve.segment import SegmentStats, hann

needs_kernel = pytest.mark.skipif(
    not segment.KERNEL.available, reason="the compiled kernel is not built (no C compiler at install)"
)


@pytest.fixture
def kernel_choice():
    prev = segment.KERNEL.on
    yield segment.KERNEL
    if segment.KERNEL.available:
        segment.KERNEL.use(prev)


@pytest.mark.skipif(shutil.which((sysconfig.get_config_var("CC") or "cc").split()[0]) is None,
                    reason="no C compiler here")
def test_the_kernel_is_built_where_a_compiler_is():
    assert segment.KERNEL.available, ("companion/solve/_kernel.c did not build, or is stale: "
                                      "python setup.py build_ext --inplace (or pip install -v -e .)")


@needs_kernel
def test_the_kernel_refuses_wrong_dtypes_and_shapes():
    k = segment.KERNEL.module
    old, w, f, ref, r = np.zeros((8, 6)), np.zeros((12, 3)), np.zeros((12, 3)), np.zeros(6), np.ones(4)
    for args in [(old.astype(np.float32), w, f, ref, r, r, 2, 0), (old[:, :5].copy(), w, f, ref, r, r, 2, 0),
                 (old, w[:, :2], f, ref, r, r, 2, 0), (old, w, f[:11], ref, r, r, 2, 0),
                 (old, w, f, ref[:5], r, r, 2, 0), (old, w, f, ref, r[:3], r, 2, 0),
                 (old, w, f, ref, r, r, 6, 0), (old, w, f, ref, r, r, -1, 0),
                 (old, w, f, ref, np.ones(0), np.ones(0), 0, 0), (old, w.reshape(-1), f, ref, r, r, 2, 0),
                 (old, w.astype(np.float32), f, ref, r, r, 2, 0)]:
        with pytest.raises(ValueError):
            k.hop_sums(*args)
    with pytest.raises((ValueError, BufferError)):  # numpy says ValueError: not contiguous
        k.hop_sums(np.zeros((8, 12))[:, ::2], w, f, ref, r, r, 2, 0)


def _loop_sums(rows, b, hops, rise, fall):
    """Each hop's rows added one by one, in order, from 0.0: plain Python floats."""
    out = np.zeros((hops, 3, 6))
    for j in range(hops):
        hop = rows[j * b:(j + 1) * b]
        for c in range(6):
            s = r = f = 0.0
            for i in range(b):
                s += hop[i][c]
                r += rise[i] * hop[i][c]
                f += fall[i] * hop[i][c]
            out[j, :, c] = s, r, f
    return out


@settings(max_examples=150, deadline=None)
@given(b=st.integers(1, 40), hops=st.integers(0, 12), n_old=st.integers(0, 90), extra=st.integers(0, 39),
       var_at=st.integers(0, 14), scale=st.integers(-12, 6),
       layout=st.sampled_from(["halves", "apart", "strided"]), seed=st.integers(0, 2**32 - 1),
       zeros=st.booleans())
def test_hop_sums_equal_the_numpy_reference_and_add_in_row_order(b, hops, n_old, extra, var_at, scale,
                                                                  layout, seed, zeros):
    rng = np.random.default_rng(seed)
    n_old = min(n_old, hops * b)
    n = hops * b - n_old + extra
    x = rng.normal(size=(n_old + n, 6)) * 10.0**scale + rng.normal(size=6)
    if zeros:  # signed zeros: each sum starts from +0.0, as numpy's reduction does
        x[rng.random(x.shape) < 0.5] = -0.0
    ref = x[0].copy() if x.shape[0] and rng.random() < 0.5 else np.zeros(6)
    old, new = x[:n_old] - ref, x[n_old:]
    if layout == "halves":  # the pipeline's rows: w and f the two halves of one array
        w, f = new[:, :3], new[:, 3:]
    elif layout == "apart":
        w, f = new[:, :3].copy(), new[:, 3:].copy()
    else:
        w, f = np.repeat(new[:, :3], 2, axis=0)[::2], np.asfortranarray(new[:, 3:])
    rise, fall = hann(2 * b)[:b], hann(2 * b)[b:]
    var_from = min(var_at, hops)
    rows = segment.rows_minus_ref(old, w, f, ref, 0, n_old + n)
    assert rows.tobytes() == np.concatenate([old, new - ref]).tobytes()
    want = segment._hop_sums_numpy(old, w, f, ref, hops, rise, fall, var_from)
    loop = _loop_sums(rows.tolist(), b, hops, rise.tolist(), fall.tolist())
    for got, truth in zip(want[:3], loop.transpose(1, 0, 2), strict=True):
        assert got.tobytes() == truth.tobytes()
    assert want[3].shape == (hops - var_from, 6)
    if segment.KERNEL.available:
        kern = segment._hop_sums_kernel(old, w, f, ref, hops, rise, fall, var_from)
        for got, truth in zip(kern, want, strict=True):
            assert got.shape == truth.shape
            assert got.tobytes() == truth.tobytes()  # bit for bit, signed zeros included


def _summaries(taper, hop, max_blocks, t, x, cuts):
    s = SegmentStats(taper, hop, sample_period_s=0.01, max_blocks=max_blocks)
    out, a = [], 0
    for c in [*cuts, len(t)]:
        s.add(t[a:c], x[a:c, :3], x[a:c, 3:])
        a = c
        if s.n:
            out.append(s.summary())
    return out


@needs_kernel
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(n=st.integers(1, 6000), hop=st.integers(2, 80), taper=st.integers(0, 400),
       max_blocks=st.sampled_from([16, 32, 64]), cuts=st.lists(st.integers(0, 6000), max_size=6),
       seed=st.integers(0, 2**32 - 1))
def test_segment_summaries_are_the_same_with_the_kernel_and_without(n, hop, taper, max_blocks, cuts, seed,
                                                                   kernel_choice):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 0.01
    x = rng.normal(size=(n, 6)) * [1e-5, 1e-5, 1e-5, 1e-2, 1e-2, 1e-2] + [1e-5, 0, 7e-5, 0, 0, -9.8]
    cuts = sorted(c for c in cuts if c < n)
    kernel_choice.use(False)
    want = _summaries(taper, hop, max_blocks, t, x, cuts)
    kernel_choice.use(True)
    got = _summaries(taper, hop, max_blocks, t, x, cuts)
    assert len(got) == len(want)
    for g, w in zip(got, want, strict=True):
        for a, b in zip(g, w, strict=True):
            if isinstance(a, np.ndarray):
                assert a.tobytes() == b.tobytes()
            else:
                assert a == b or (a != a and b != b)


def test_side_by_side_sees_only_the_two_halves_of_one_array():
    x = np.arange(60.0).reshape(10, 6)
    v = segment.side_by_side(x[:, :3], x[:, 3:])
    assert v is not None and np.array_equal(v, x) and not v.flags.writeable
    assert np.array_equal(segment.side_by_side(x[2:7, :3], x[2:7, 3:]), x[2:7])
    y = np.arange(60.0).reshape(10, 6)
    for a, b in [(x[:, 3:], x[:, :3]), (x[:, :3], y[:, 3:]), (x[:, :3].copy(), x[:, 3:].copy()),
                 (x[:, 1:4], x[:, 3:]), (x[::2, :3], x[::2, 3:]), (x[:5, :3], x[5:, 3:]),
                 (x[:, :3].astype(np.float32), x[:, 3:].astype(np.float32))]:
        assert segment.side_by_side(a, b) is None


@settings(max_examples=30, deadline=None)
@given(n=st.integers(1, 3000), hop=st.integers(2, 60), taper=st.integers(0, 200),
       cuts=st.lists(st.integers(0, 3000), max_size=5), seed=st.integers(0, 2**32 - 1))
def test_views_of_one_array_give_the_summaries_of_separate_copies(n, hop, taper, cuts, seed):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 0.01
    x = rng.normal(size=(n, 6)) * [1e-5, 1e-5, 1e-5, 1e-2, 1e-2, 1e-2] + [1e-5, 0, 7e-5, 0, 0, -9.8]
    cuts = sorted(c for c in cuts if c < n)
    a, b = SegmentStats(taper, hop, sample_period_s=0.01), SegmentStats(taper, hop, sample_period_s=0.01)
    lo = 0
    for c in [*cuts, n]:
        a.add(t[lo:c], x[lo:c, :3], x[lo:c, 3:])  # the pipeline's layout: halves of its rows
        b.add(t[lo:c], x[lo:c, :3].copy(), x[lo:c, 3:].copy())
        lo = c
    for p, q in zip(a.summary(), b.summary(), strict=True):
        assert p.tobytes() == q.tobytes() if isinstance(p, np.ndarray) else p == q or (p != p and q != q)
