"""The fills' ledger (companion.stream.fills) against the batch bound it streams
(companion.nav.strapdown.fill_variance), fed in any pieces, sample by sample or in arrays; and
the bound itself against a Monte Carlo of filled broadband noise."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.nav.strapdown import fill_variance
from companion.stream.fills import FillLedger, FillMark, variance_between

EMPTY = FillMark(0.0, np.zeros(3), 0)


def signal(seed: int, n: int, loss: float, burst: int):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 0.01
    w = rng.normal(0.0, 1e-3, (n, 3)) + np.sin(t)[:, None] * [1e-2, -2e-2, 3e-2]
    real = np.ones(n, dtype=bool)
    for start in np.flatnonzero(rng.random(n) < loss / burst):
        real[start:start + int(rng.integers(1, burst + 1))] = False
    return t, w, real


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(3, 400), loss=st.floats(0.0, 0.5), burst=st.integers(1, 12),
       cuts=st.lists(st.integers(0, 400), max_size=6), one_by_one=st.booleans())
def test_the_ledger_fed_in_pieces_is_the_batch_bound(seed, n, loss, burst, cuts, one_by_one):
    t, w, real = signal(seed, n, loss, burst)
    ledger = FillLedger()
    edges = sorted({0, n, *[c for c in cuts if c < n]})
    for a, b in itertools.pairwise(edges):
        if one_by_one:
            for k in range(a, b):
                ledger.push(*w[k].tolist(), bool(real[k]))
        else:
            ledger.feed(w[a:b], real[a:b])
    got = variance_between(EMPTY, ledger.mark(), 0.01)
    try:
        want = fill_variance(t, w, real)
    except ValueError:  # fills, but fewer than three real trios to measure the roughness on
        assert got == math.inf
        return
    assert got == pytest.approx(want, rel=1e-9, abs=1e-30)


def test_between_two_marks_only_what_lies_between_counts():
    t, w, real = signal(3, 3000, 0.2, 4)
    ledger = FillLedger()
    ledger.feed(w[:1000], real[:1000])
    a = ledger.mark()
    ledger.feed(w[1000:], real[1000:])
    b = ledger.mark()
    alone = fill_variance(t[1000:], w[1000:], real[1000:])
    # the runs after the mark, one across it in full (counted here by a plain loop)
    runs, m = [], 0
    for arrived in real[1000:]:
        if arrived:
            runs.append(m)
            m = 0
        else:
            m += 1
    runs.append(m)
    assert b.runs_sq - a.runs_sq >= sum(r * r for r in runs)
    assert variance_between(a, b, 0.01) == pytest.approx(alone, rel=0.02)
    assert variance_between(b, b, 0.01) == 0.0
    ledger.feed(w[:5], np.ones(5, dtype=bool))  # real samples only: nothing added
    assert variance_between(b, ledger.mark(), 0.01) == 0.0


def test_a_gap_not_filled_joins_no_trio_across_it():
    w = np.array([[0.0, 0, 0], [1.0, 0, 0], [0.0, 0, 0], [5.0, 0, 0], [0.0, 0, 0]])
    ledger = FillLedger()
    ledger.feed(w[:2], None)
    ledger.resume()
    ledger.feed(w[2:], None)
    assert ledger.rough_count == 1  # only (0, 5, 0): the trios across the gap are not measured
    assert ledger.rough_sum[0] == pytest.approx(25.0)


def test_the_bound_covers_the_error_of_filled_broadband_noise():
    """Broadband noise (no model predicts it), lost at random and filled by the mean of its
    neighbours (what an interpolator can do at best on white noise): the integral's error over the
    Monte Carlo lies within the ledger's sigma (z rms <= 1.1) and is not far below it (>= 0.5)."""
    rng = np.random.default_rng(7)
    z = []
    for _ in range(200):
        n = 2000
        x = rng.normal(0.0, 1.0, (n, 3))
        real = rng.random(n) > 0.2
        real[[0, -1]] = True
        filled = x.copy()
        idx = np.flatnonzero(real)
        for k in range(3):
            filled[~real, k] = np.interp(np.flatnonzero(~real), idx, x[idx, k])
        ledger = FillLedger()
        ledger.feed(filled, real)
        var = variance_between(EMPTY, ledger.mark(), 0.01)
        z.append(((filled - x).sum(axis=0) * 0.01) / math.sqrt(var))
    rms = float(np.sqrt(np.mean(np.square(z))))
    assert 0.5 <= rms <= 1.1, rms
