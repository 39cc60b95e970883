"""The stateful parts of the stationarity detector (companion.detect.stationarity), one job each.

* :class:`LowPass` - the exact integer trapezoid; state: the last 2M inputs and the running sums.
* :class:`NoiseModel` - no state: what the trapezoid makes of white noise and of the sensor's
  resolution (the variance floors), shared by the parts below.
* :class:`Acquisition` - the settle ring of the last J blocks and the tests that (re)acquire rest.
* :class:`RestReference` - the rest mean r and noise s^2 of y, refined from a sliding window of the
  rest's own blocks; also the block-mean scatter that weights the block test.
* :class:`BlockTest` - the slower block-mean test of a rest, and the scatter kept from the
  previous rest (the prior).

Each part has a scalar ``update`` (one block, the reference: the live path runs it) and, where the
replay needs one, a many-block counterpart that computes what K updates would do with the same
float operations in the same order (arrays over blocks); ``snapshot()`` names the whole state as
plain values, and tests/test_stationarity.py checks that both paths leave the same snapshot.
"""

from __future__ import annotations

import itertools
import math
from collections import deque
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from companion.detect.stats import (
    _QUANTA,
    MAX_BLOCK_LEN,
    MAX_HALF_WINDOW,
    _pymax,
    block_moments,
    chi2_isf,
    trapezoid_run,
    trapezoid_weights,
)
from companion.settings import DetectorSettings

SETTLE_REJECT_PROBABILITY = 1e-3  # chance that a true rest fails one acquisition test (retried)
# per test of a settle ring across a gap (Acquisition._joins: each side's trend, each block against
# the other side's mean; chi-square, 6 dof). A rejected ring slides on until its J blocks all
# follow the gap: the rest starts later, never earlier. With the within-block noise estimated,
# 15 % of true joins fail (white noise through the detector); 1e-3 fails 3 %, but let 3 more of
# 2880 gaps swept across brakings start a rest in the braking, 2-3 s early.
JOIN_REJECT_PROBABILITY = 1e-2
MIN_REFERENCE_BLOCKS = 8  # rest blocks before r, s^2 come from the rest itself
MIN_BLOCK_TEST_BLOCKS = 64  # rest blocks before the block-mean test runs (its variance from them)
PRIOR_NOISE_RATIO = 2.0  # a previous rest's block scatter applies while the noise is within this
INITIAL_VARIANCE_INFLATION = 2.0  # s^2 from only J blocks is uncertain: be less sensitive at first
# Screening bounds of the many-block tests (Acquisition.skip_many, BlockTest.screen_many): a
# relative slack far above float64 round-off, and the error of the approximate line-fit variance.
_SCREEN_SLACK = 1e-9
_LINE_VAR_ERROR = 2.0**-40  # times the block's plain variance (the error is below 2^-48 of it)


# ----------------------------------------------------------------------------- low-pass


class LowPass:
    """Trapezoid low-pass of 6 integer channels: two cascaded boxcars of M samples, exact.

    Recursion (difference of the two boxcars): S_k = S_(k-1) + x_k - 2 x_(k-M) + x_(k-2M),
    T_k = T_(k-1) + S_k, so T_k = sum_j w_j x_(k-j) with the taps of
    :func:`~companion.detect.stats.trapezoid_weights`. The state, as scipy.signal.lfilter's zi:
    the last 2M inputs and S, T (:meth:`snapshot`). The first 2M - 2 outputs see zeros before the
    start (warm-up).
    """

    def __init__(self, half_window: int):
        if not 1 <= half_window <= MAX_HALF_WINDOW:
            raise ValueError(f"half_window must be in [1, {MAX_HALF_WINDOW}], got {half_window}")
        self.half_window = half_window
        self.reset()

    def reset(self) -> None:
        """Zero state: as if 2M zeros had been filtered (the next 2M - 2 outputs are warm-up)."""
        self._hist: list[tuple[int, ...]] = [(0,) * 6] * (2 * self.half_window)  # ring, oldest at _pos
        self._pos = 0
        self._st = [0] * 12  # S (6), then T (6)

    def snapshot(self) -> dict:
        """The filter state: the last 2M inputs (oldest first), S and T."""
        h = self._hist[self._pos:] + self._hist[:self._pos]
        return {"x_last": [list(x) for x in h], "S": self._st[:6], "T": self._st[6:]}

    def run(self, v: np.ndarray) -> np.ndarray:
        """Filter a (6, n) int64 block; returns T (6, n) int64 and keeps the state."""
        m, n = self.half_window, v.shape[1]
        if n == 0:
            return np.empty((6, 0), dtype=np.int64)
        hist = np.asarray(self._hist[self._pos:] + self._hist[:self._pos], dtype=np.int64).T
        t, st = trapezoid_run(v, hist, np.asarray(self._st, dtype=np.int64))
        last = v[:, n - 2 * m:] if n >= 2 * m else np.concatenate([hist[:, n:], v], axis=1)
        self._hist = [tuple(r) for r in last.T.tolist()]
        self._pos = 0
        self._st = st.tolist()
        return t

    def step(self, v0: int, v1: int, v2: int, v3: int, v4: int, v5: int) -> tuple[int, ...]:
        """One sample of :meth:`run`, in plain integers (the live path: no numpy overhead)."""
        h, p, m, st = self._hist, self._pos, self.half_window, self._st
        old = h[p]  # x_(k-2M)
        pm = p + m
        mid = h[pm - 2 * m if pm >= 2 * m else pm]  # x_(k-M)
        h[p] = (v0, v1, v2, v3, v4, v5)
        self._pos = p + 1 if p + 1 < 2 * m else 0
        s0 = st[0] + v0 - 2 * mid[0] + old[0]
        s1 = st[1] + v1 - 2 * mid[1] + old[1]
        s2 = st[2] + v2 - 2 * mid[2] + old[2]
        s3 = st[3] + v3 - 2 * mid[3] + old[3]
        s4 = st[4] + v4 - 2 * mid[4] + old[4]
        s5 = st[5] + v5 - 2 * mid[5] + old[5]
        t0, t1, t2 = st[6] + s0, st[7] + s1, st[8] + s2
        t3, t4, t5 = st[9] + s3, st[10] + s4, st[11] + s5
        self._st = [s0, s1, s2, s3, s4, s5, t0, t1, t2, t3, t4, t5]
        return t0, t1, t2, t3, t4, t5


# ----------------------------------------------------------------------------- noise model


class NoiseModel:
    """The low-passed noise, without state: y is the trapezoid sum of the quantised channels.

    ``w2`` = Var(y) / Var(x) for white x; ``kappa`` = Var(block mean of y) / Var(y) for white
    input, ``kappa_line`` the share of Var(y) a straight line fitted per block absorbs;
    ``to_si`` turns trapezoid sums into rad/s and m/s^2; :meth:`floor` is the smallest credible
    variance of y at rest.
    """

    def __init__(self, half_window: int, block_len: int, gyro_lsb_rad_s: float,
                 accel_lsb_m_s2: float):
        m = half_window
        self.weights = trapezoid_weights(m)
        self.w2 = float(np.sum(self.weights**2))  # Var(T) / Var(x) for white x (q units)
        self.to_si = [q / (m * m) for q in _QUANTA]  # trapezoid sum -> physical units
        self.lsb = (gyro_lsb_rad_s,) * 3 + (accel_lsb_m_s2,) * 3
        # kappa: Var(block mean of y) / Var(y) for white input (Bartlett: sum of the
        # autocorrelation of the taps over the block, e.g. Priestley, Spectral Analysis, 5.3)
        self.kappa, self.kappa_line = self._white_fractions(block_len)
        self.block_len = block_len
        self._run_kappa: dict[int, float] = {1: self.kappa}

    def run_kappa(self, k: int) -> float:
        """Var(mean of y over k adjacent blocks) / Var(y) for white input (the kappa of k B
        samples; adjacent block means are correlated over the trapezoid's reach)."""
        if k not in self._run_kappa:
            self._run_kappa[k] = self._white_fractions(k * self.block_len)[0]
        return self._run_kappa[k]

    def _white_fractions(self, b: int) -> tuple[float, float]:
        """For white input: Var(block mean of y) / Var(y), and the share of Var(y) a straight
        line fitted per block absorbs, tr(P R) / b (P: projector on {1, k}; R: correlation of
        y from the taps; e.g. Priestley, Spectral Analysis and Time Series, sec. 5.3)."""
        w = self.weights
        rho = np.correlate(w, w, mode="full") / self.w2  # lags -(2M-2) .. 2M-2
        lags = np.arange(-(len(w) - 1), len(w))
        k = np.arange(b, dtype=np.float64)
        basis = [np.full(b, 1.0 / math.sqrt(b)), (k - k.mean()) / np.linalg.norm(k - k.mean())]
        quad = []
        for e in basis:
            acc = 0.0
            for lag, r in zip(lags.tolist(), rho.tolist(), strict=True):
                if abs(lag) < b:
                    acc += r * float(np.dot(e[:b - abs(lag)], e[abs(lag):]))
            quad.append(acc)
        return quad[0] / b, (quad[0] + quad[1]) / b

    def floor(self, c: int, r_c: float) -> float:
        """Smallest credible variance of y at rest (trapezoid units): the sensor's own resolution.

        int16 fields: uniform quantisation, LSB^2/12; float32 fields (HIGHRES_IMU): half an ulp
        of the reading; and 16 fixed-point quanta. Without it a noiseless or truncated stream would
        make s^2 = 0 and every last-bit flip "motion".
        """
        q = _QUANTA[c]
        x = abs(r_c) * self.to_si[c]
        var_si = max(self.lsb[c] ** 2 / 12.0, (x * 2.0**-23) ** 2 / 12.0, (16.0 * q) ** 2)
        return var_si / (q * q) * self.w2

    def floors(self, r: list[float]) -> list[float]:
        return [self.floor(c, r[c]) for c in range(6)]

    def floor_many(self, r_abs: np.ndarray) -> np.ndarray:
        """:meth:`floor` for (W, 6) |r| at once, to within a few ulps (screening only)."""
        q = np.array(_QUANTA)
        x = r_abs * np.array(self.to_si)
        lsb2 = np.array(self.lsb) ** 2 / 12.0
        var_si = np.maximum(np.maximum(lsb2, (x * 2.0**-23) ** 2 / 12.0), (16.0 * q) ** 2)
        return var_si / (q * q) * self.w2


# ----------------------------------------------------------------------------- acquisition


class RestStart(NamedTuple):
    """An accepted settle ring: what the new rest starts from (trapezoid units)."""

    r: list[float]  # mean of the J block means of y
    s2: list[float]  # first s^2: inflated peak of block variance + deviation, or the noise
    within: list[float]  # within-block noise of y (scatter about a line per block), floored
    floors: list[float]  # NoiseModel.floor at r
    r_var: list[float] | None = None  # variance of r itself (None: known exactly)


class Acquisition:
    """Rest is (re)acquired when the last J blocks agree (module docstring of
    companion.detect.stationarity): block means within the chi-square bound (6 (J - 1) dof) of the
    within-block noise, the low-passed gyro below ``max_rate``, the block means' jitter below
    the configured rms. State: the settle ring of the last J blocks' moments."""

    def __init__(self, cfg: DetectorConfig, noise: NoiseModel):
        self.settle_blocks = cfg.settle_blocks
        self.max_rate_rad_s = cfg.max_rate_rad_s
        self.max_rate_jitter_rad_s = cfg.max_rate_jitter_rad_s
        self.max_accel_jitter_m_s2 = cfg.max_accel_jitter_m_s2
        self.q_settle = chi2_isf(SETTLE_REJECT_PROBABILITY, 6 * (cfg.settle_blocks - 1))
        self.q_join = chi2_isf(JOIN_REJECT_PROBABILITY, 6)
        self.noise = noise
        self.delay = 2 * cfg.half_window - 2  # the trapezoid's reach before a block's first sample
        self.trim_len = cfg.edge_trim_len
        # per block: (mean, variance, variance about a line, forced), lists of 6, then its first
        # sample's index and the index of the first sample after the newest gap before it
        self.ring: deque[tuple[list[float], list[float], list[float], bool, int, int]] = deque(
            maxlen=cfg.settle_blocks)

    def snapshot(self) -> dict:
        return {"settle_ring": list(self.ring)}

    @property
    def ready(self) -> bool:
        """J blocks in the ring: the next update gives a verdict."""
        return len(self.ring) == self.settle_blocks

    def clear(self) -> None:
        self.ring.clear()

    @property
    def onset(self) -> int:
        """Index of the first sample in the low-pass window of the ring's oldest block: where a
        rest acquired on this ring began."""
        return self.ring[0][4] - self.delay

    def update(self, mu: list[float], var: list[float], var_line: list[float],
               forced: bool, start: int = 0, resumed: int = 0) -> RestStart | None:
        """One block's moments (block_moments) and forced flag; a RestStart if the last J blocks
        are at rest (None also while fewer than J blocks were seen: see :attr:`ready`). start:
        the index of the block's first sample; resumed: the index of the first sample after the
        newest gap of lost samples before it (0: none)."""
        self.ring.append((mu, var, var_line, forced, start, resumed))
        if len(self.ring) < self.settle_blocks:
            return None
        return self._test()

    def _test(self) -> RestStart | None:
        blocks = list(self.ring)
        if any(b[3] for b in blocks):
            return None
        noise = self.noise
        nb = len(blocks)
        r = [sum(b[0][c] for b in blocks) / nb for c in range(6)]
        floors = noise.floors(r)
        # noise of y from the scatter about a line in each block: a smooth motion (braking,
        # a turn) does not pass for noise, vibration and white noise do
        within = [max(sum(b[2][c] for b in blocks) / nb / (1.0 - noise.kappa_line), floors[c])
                  for c in range(6)]
        dev2 = [[(b[0][c] - r[c]) ** 2 for c in range(6)] for b in blocks]
        scatter = [sum(d[c] for d in dev2) / nb for c in range(6)]
        # physical bounds: what still counts as rest (module docstring). Motion moves the block
        # means; vibration, even aliased to a few Hz, stays inside the blocks and is not bounded.
        k_g, k_a = noise.to_si[0], noise.to_si[3]
        if math.sqrt(r[0] ** 2 + r[1] ** 2 + r[2] ** 2) * k_g > self.max_rate_rad_s:
            return None
        if math.sqrt(scatter[0] + scatter[1] + scatter[2]) * k_g > self.max_rate_jitter_rad_s:
            return None
        if math.sqrt(scatter[3] + scatter[4] + scatter[5]) * k_a > self.max_accel_jitter_m_s2:
            return None
        # do the block means agree as well as the within-block noise predicts? chi2, 6(J-1) dof
        q = sum(d[c] / (noise.kappa * within[c]) for d in dev2 for c in range(6))
        if q > self.q_settle:
            return None
        if not self._joins(blocks, within):
            return None
        peak = [max(b[1][c] + d[c] for b, d in zip(blocks, dev2, strict=True)) for c in range(6)]
        s2 = [INITIAL_VARIANCE_INFLATION * max(peak[c], within[c]) for c in range(6)]
        # r is the mean of only J block means: its variance, the larger of what their scatter
        # (unbiased, J - 1 dof) and the within-block noise predict, over J. A ring whose oldest
        # block still holds the end of a braking passes the test above (its means agree within
        # their noise) yet puts r that far off: the block test must not take that for motion
        # once the next block arrives (BlockTest.fails adds it to a block mean's variance).
        r_var = [max(scatter[c] * nb / (nb - 1), noise.kappa * within[c]) / nb for c in range(6)]
        return RestStart(r, s2, within, floors, r_var)

    def _joins(self, blocks: list, within: list[float]) -> bool:
        """Does a ring that spans gaps of lost samples hold one rest across each of them? True
        for a ring without gaps. within: the ring's within-block noise of y (as in _test).

        y changed unobserved in a gap, so blocks that agree with the ring's mean are not enough:
        blocks each side of a braking's peak agree within the ride's shake (the V the blocks
        lost in the gap would have shown). At each gap, with JOIN_REJECT_PROBABILITY per test
        (chi-square, 6 dof), on the ring's noise: (1) neither side has a trend (the least-squares
        slope of its block means over their times, of variance kappa within / S_xx); (2) every
        block on one side agrees with the mean of the other side, the way BlockTest tests a
        block against r: at rest the two are independent (the low-pass restarts after a gap),
        of variances kappa within and kappa_k within for k adjacent blocks (NoiseModel.
        run_kappa). And a rest acquired across a gap begins before it: the samples before the
        newest gap must lie within the rest's edge trim (``trim_len`` samples from its onset),
        so that the rest's statistics never join the two sides (companion.pipeline keeps the
        trim out of them, and knows of no gap before the rest began)."""
        cuts = [p for p in range(1, len(blocks)) if blocks[p][5] > blocks[p - 1][4]]
        if not cuts:
            return True
        if blocks[cuts[-1]][5] - (blocks[0][4] - self.delay) > self.trim_len:
            return False
        noise = self.noise
        for p in cuts:
            sides = []
            for side, edges in ((blocks[:p], [c for c in cuts if c < p]),
                                (blocks[p:], [c - p for c in cuts if c > p])):
                k = len(side)
                if k >= 2:  # no trend
                    x = [b[4] / noise.block_len for b in side]
                    xm = sum(x) / k
                    sxx = sum((v - xm) ** 2 for v in x)
                    stat = sum(sum((v - xm) * b[0][c] for v, b in zip(x, side, strict=True)) ** 2
                               / (sxx * noise.kappa * within[c]) for c in range(6))
                    if stat > self.q_join:
                        return False
                bounds = [0, *edges, k]
                # Var(side mean) / Var(y): independent pieces of adjacent blocks, weighted k_i / k
                frac = sum(((hi - lo) / k) ** 2 * noise.run_kappa(hi - lo)
                           for lo, hi in itertools.pairwise(bounds))
                sides.append((side, frac, [sum(b[0][c] for b in side) / k for c in range(6)]))
            (s0, f0, m0), (s1, f1, m1) = sides
            for here, frac_other, mean_other in ((s1, f0, m0), (s0, f1, m1)):
                for b in here:  # each block against the other side's mean
                    stat = sum((b[0][c] - mean_other[c]) ** 2
                               / ((noise.kappa + frac_other) * within[c]) for c in range(6))
                    if stat > self.q_join:
                        return False
        return True

    def skip_many(self, y3: np.ndarray, mu: np.ndarray, var: np.ndarray, var_line: np.ndarray,
                  forced: np.ndarray, start: int = 0, resumed: int = 0) -> int:
        """K blocks (6, K, B) with their (K, 6) moments (var_line approximate) and (K,) forced
        flags: how many leading blocks surely fail to acquire, with the ring updated past them.

        The test of :meth:`update` on every window of J blocks is bounded from the safe side
        (within-block noise from above, deviations from below, relative slack for the rest) so
        that a window it rejects is rejected by the exact test too. The first window it cannot
        reject stops the run; the ring is rebuilt from exact block moments.
        """
        nj = self.settle_blocks
        nblk = mu.shape[0]
        a0 = len(self.ring)
        old = list(self.ring)
        if a0:  # the windows reach back into the settle ring
            mu = np.concatenate([np.array([e[0] for e in old]), mu])
            var = np.concatenate([np.array([e[1] for e in old]), var])
            var_line = np.concatenate([np.array([e[2] for e in old]), var_line])
            forced = np.concatenate([np.array([e[3] for e in old], dtype=bool), forced])
        first = max(0, nj - 1 - a0)  # first block whose end runs the test
        done = nblk
        if first < nblk:
            ends = a0 + np.arange(first, nblk)  # newest entry of each window
            win = ends[:, None] - (nj - 1) + np.arange(nj)  # (W, J) entries
            maybe = self._screen(mu[win], var[win], var_line[win], forced[win])
            if maybe.any():
                done = first + int(np.argmax(maybe))
        # the settle ring after block done - 1, from exact moments
        entries = old[max(0, a0 + done - nj):]
        b = y3.shape[2]
        for k in range(max(0, done - nj), done):
            entries.append((*block_moments(y3[:, k, :]), bool(forced[a0 + k]), start + k * b,
                            resumed))
        self.ring = deque(entries[-nj:], maxlen=nj)
        return done

    def _screen(self, mu: np.ndarray, var: np.ndarray, var_line: np.ndarray,
                forced: np.ndarray) -> np.ndarray:
        """For windows (W, J, 6): False where :meth:`_test` surely rejects."""
        noise = self.noise
        nj = mu.shape[1]
        lo, hi = 1.0 - _SCREEN_SLACK, 1.0 + _SCREEN_SLACK
        r = mu.sum(axis=1) / nj
        # |r_exact - r| (any summation order) and the subtraction's rounding stay below this
        delta = nj * 2.0**-45 * np.abs(mu).max(axis=1)
        dev = np.maximum(np.abs(mu - r[:, None]) - delta[:, None], 0.0)
        dev2 = dev * dev
        scatter = dev2.sum(axis=1) / nj
        k_g, k_a = noise.to_si[0], noise.to_si[3]
        fail = forced.any(axis=1)
        fail |= np.sqrt((r[:, :3] ** 2).sum(axis=1)) * k_g * lo > self.max_rate_rad_s
        fail |= np.sqrt(scatter[:, :3].sum(axis=1)) * k_g * lo > self.max_rate_jitter_rad_s
        fail |= np.sqrt(scatter[:, 3:].sum(axis=1)) * k_a * lo > self.max_accel_jitter_m_s2
        within_line = (var_line.sum(axis=1) + _LINE_VAR_ERROR * var.sum(axis=1)) / nj
        within = np.maximum(within_line / (1.0 - noise.kappa_line),
                            noise.floor_many(np.abs(r) + delta)) * hi
        q = (dev2 / (noise.kappa * within[:, None])).sum(axis=(1, 2))
        fail |= q * lo > self.q_settle
        return ~fail


# ----------------------------------------------------------------------------- rest reference


class _Ring:
    """The reference ring: the newest ``cap`` committed rest blocks, a circular (cap, 6) buffer.

    Per entry: dm = block mean of y - anchor, and the block's variance. Arrays, so that the
    many-block path reads and rewrites it without converting Python lists.
    """

    __slots__ = ("_dm", "_head", "_size", "_var")

    def __init__(self, cap: int):
        self._dm = np.zeros((cap, 6))
        self._var = np.zeros((cap, 6))
        self._head = 0  # oldest entry
        self._size = 0

    def __len__(self) -> int:
        return self._size

    def clear(self) -> None:
        self._head = self._size = 0

    def push(self, dm: list[float], var: list[float]) -> tuple[list[float], list[float]] | None:
        """Append an entry; when full, the oldest leaves and is returned as (dm, var)."""
        cap = self._dm.shape[0]
        if self._size == cap:
            h = self._head
            old = (self._dm[h].tolist(), self._var[h].tolist())
            self._dm[h] = dm
            self._var[h] = var
            self._head = h + 1 if h + 1 < cap else 0
            return old
        pos = (self._head + self._size) % cap
        self._dm[pos] = dm
        self._var[pos] = var
        self._size += 1
        return None

    def ordered(self) -> tuple[np.ndarray, np.ndarray]:
        """(dm, var), (size, 6) each, oldest first."""
        idx = (self._head + np.arange(self._size)) % self._dm.shape[0]
        return self._dm[idx], self._var[idx]

    def replace(self, dm: np.ndarray, var: np.ndarray) -> None:
        """Set the entries (k <= cap rows, oldest first)."""
        k = dm.shape[0]
        self._dm[:k] = dm
        self._var[:k] = var
        self._head, self._size = 0, k


def _recompute(dm: np.ndarray, var: np.ndarray) -> tuple[list[float], list[float], list[float]]:
    """The running sums over the reference ring's (k, 6) entries, summed afresh.

    Both paths call this. np.cumsum adds strictly left to right from 0.0 (what Python's
    sum() of floats does up to 3.11), np.float_power is the C library's pow (what x ** 2 is).
    """
    zero = np.zeros((1, 6))
    s1 = np.cumsum(np.concatenate([zero, dm]), axis=0)[-1]
    s2 = np.cumsum(np.concatenate([zero, np.float_power(dm, 2.0)]), axis=0)[-1]
    sv = np.cumsum(np.concatenate([zero, var]), axis=0)[-1]
    return s1.tolist(), s2.tolist(), sv.tolist()


class _Commits(NamedTuple):
    """What K rest blocks do to the reference (:meth:`RestReference.update_many`), per commit
    (arrays over the ``ncom`` commits) and per block (arrays over the K blocks)."""

    p0: int  # pending blocks before the run
    ncom: int  # commits the K blocks make
    cmu: np.ndarray  # (p0 + K, 6) block means: the pending ones, then the run's
    cvar: np.ndarray
    e_dm: np.ndarray | None  # (len(ring) + ncom, 6): the ring's entries, then the commits'
    e_var: np.ndarray | None
    sums: np.ndarray  # (ncom, 18): s1 | s2 | sv after each commit
    floors: np.ndarray  # (ncom, 6) floors after each commit
    r: np.ndarray  # (ncom, 6) r, s^2, 1/s^2 and block-test weights each commit computes
    s2: np.ndarray
    a: np.ndarray
    a_block: np.ndarray
    set_r: np.ndarray  # (ncom,) newest commit <= c that set r, s^2 (-1: none)
    set_ab: np.ndarray  # (ncom,) newest commit <= c that computed block-test weights (-1: none)
    r_blk: np.ndarray  # (K, 6) r and 1/s^2 in force during block k
    a_blk: np.ndarray
    ab_from: np.ndarray  # (K,) the newest commit before block k that computed weights (-1: none)


class RestReference:
    """r (rest mean of y) and s^2 (variance of y at rest), trapezoid units, from this rest.

    Blocks of a rest wait in ``pending`` for the edge trim (so the onset of motion never enters
    the reference), then are committed to a sliding window of R blocks (``ring``: block mean -
    ``anchor``, block variance) with running sums s1, s2, sv, summed afresh every R commits to
    bound their round-off. From R >= MIN_REFERENCE_BLOCKS committed blocks:
    r = anchor + s1 / k, s^2 = max(sv / k + scatter of the block means, floor), a = 1 / s^2; from
    MIN_BLOCK_TEST_BLOCKS, the block-test weights 1 / (scatter inflated by 1 + 2 sqrt(2 / k)).
    """

    def __init__(self, trim_blocks: int, reference_blocks: int, noise: NoiseModel):
        self.trim_blocks = trim_blocks
        self.reference_blocks = reference_blocks
        self.noise = noise
        self.pending: deque[tuple[list[float], list[float]]] = deque()  # (mean, var) per block
        self.ring = _Ring(reference_blocks)
        self.anchor = [0.0] * 6
        self.sums = [[0.0] * 6 for _ in range(3)]  # sum(mu - anchor), sum((mu - anchor)^2), sum v
        self.commits = 0
        self.floors = [0.0] * 6
        self.r = [0.0] * 6  # rest mean of y (trapezoid-sum units)
        self.s2 = [math.inf] * 6
        self.a = [0.0] * 6  # 1 / s^2
        self.r_col = np.zeros((6, 1))  # r, a and s^2 as columns for the array path
        self.a_col = np.zeros((6, 1))
        self.s2_col = np.full((6, 1), math.inf)
        # the variance of r itself while r is the settle ring's mean (RestStart.r_var); None
        # once r comes from this rest's own committed blocks
        self.r_var: list[float] | None = None

    def snapshot(self) -> dict:
        return {
            "pending": list(self.pending), "ring": [x.tolist() for x in self.ring.ordered()],
            "anchor": list(self.anchor), "sums": self.sums, "commits": self.commits,
            "floors": list(self.floors), "r": list(self.r), "s2": list(self.s2), "a": list(self.a),
            "r_var": self.r_var,
        }

    def start(self, rest: RestStart) -> None:
        """A rest was acquired: r, s^2 from its settle ring, the window empty."""
        self.anchor = rest.r
        self.floors = rest.floors
        self._set(rest.r, rest.s2)
        self.r_var = None if rest.r_var is None else list(rest.r_var)
        self.ring.clear()
        self.sums = [[0.0] * 6 for _ in range(3)]
        self.commits = 0

    def clear(self) -> None:
        """The rest ended: its blocks are forgotten (r, s^2 stay until the next rest starts)."""
        self.pending.clear()
        self.ring.clear()

    def _set(self, r: list[float], s2: list[float]) -> None:
        self.r = list(r)
        self.s2 = list(s2)
        self.a = [1.0 / v for v in s2]
        self.r_col = np.array(self.r).reshape(6, 1)
        self.a_col = np.array(self.a).reshape(6, 1)
        self.s2_col = np.array(self.s2).reshape(6, 1)

    def update(self, mu: list[float], var: list[float]) -> list[float] | None:
        """One rest block's mean and variance; the block-test weights if this commit computed
        them (the rest has MIN_BLOCK_TEST_BLOCKS committed blocks), else None."""
        self.pending.append((mu, var))
        weights = None
        while len(self.pending) > self.trim_blocks:
            w = self._commit(*self.pending.popleft())
            weights = w if w is not None else weights
        return weights

    def _commit(self, mu: list[float], var: list[float]) -> list[float] | None:
        """A rest block older than the edge trim updates the reference r and the noise s^2."""
        dm = [m - a for m, a in zip(mu, self.anchor, strict=True)]
        ring = self.ring
        popped = ring.push(dm, var)
        s1, s2, sv = self.sums
        if popped is not None:
            odm, ovar = popped
            s1 = [x + d - o for x, d, o in zip(s1, dm, odm, strict=True)]
            s2 = [x + d * d - o * o for x, d, o in zip(s2, dm, odm, strict=True)]
            sv = [x + v - o for x, v, o in zip(sv, var, ovar, strict=True)]
        else:
            s1 = [x + d for x, d in zip(s1, dm, strict=True)]
            s2 = [x + d * d for x, d in zip(s2, dm, strict=True)]
            sv = [x + v for x, v in zip(sv, var, strict=True)]
        self.commits += 1
        if self.commits % self.reference_blocks == 0:  # bound the running-sum round-off
            s1, s2, sv = _recompute(*ring.ordered())
            self.floors = self._floors_of(s1, len(ring))
        self.sums = [s1, s2, sv]
        k = len(ring)
        if k < MIN_REFERENCE_BLOCKS:
            return None
        mean_dm = [x / k for x in s1]
        scatter = [max(q / k - m * m, 0.0) for q, m in zip(s2, mean_dm, strict=True)]
        # mean square of y about r: within-block variance + scatter of the block means
        var_y = [max(v / k + sc, fl) for v, sc, fl in zip(sv, scatter, self.floors, strict=True)]
        self._set([a + m for a, m in zip(self.anchor, mean_dm, strict=True)], var_y)
        self.r_var = None
        if k < MIN_BLOCK_TEST_BLOCKS:
            return None
        inflate = (1.0 + 2.0 * math.sqrt(2.0 / k)) * k / (k - 1)  # unbiased, then margin
        kappa = self.noise.kappa
        return [1.0 / (max(sc, kappa * fl) * inflate)
                for sc, fl in zip(scatter, self.floors, strict=True)]

    def _floors_of(self, s1: list[float], k: int) -> list[float]:
        return [self.noise.floor(c, self.anchor[c] + s1[c] / k) for c in range(6)]

    def update_many(self, mu: np.ndarray, var: np.ndarray) -> _Commits:
        """What :meth:`update` would do for K blocks ((K, 6) means and variances), as array
        recurrences; nothing is applied (:meth:`apply` takes the state after some of them).

        Every float operation is :meth:`_commit`'s, in its order: running sums as cumulative
        sums over interleaved (+new, -oldest) terms (np.cumsum adds strictly left to right), the
        exact recomputation every R commits by the same code (_recompute), then r, s^2, 1/s^2
        and the block-test weights per commit, elementwise.
        """
        nblk = mu.shape[0]
        big_t, big_r = self.trim_blocks, self.reference_blocks
        anchor = np.array(self.anchor)
        p0 = len(self.pending)
        cmu, cvar = mu, var
        if p0:
            cmu = np.concatenate([np.array([e[0] for e in self.pending]), mu])
            cvar = np.concatenate([np.array([e[1] for e in self.pending]), var])
        ncom = max(0, p0 + nblk - big_t)  # commit c ends block c + big_t - p0 of this run
        c0, l0 = self.commits, len(self.ring)
        ring_dm, ring_var = self.ring.ordered()
        r0, a0 = np.array(self.r), np.array(self.a)
        e_dm = e_var = None
        if ncom:
            dm = cmu[:ncom] - anchor
            cv = cvar[:ncom]
            if l0:
                e_dm = np.concatenate([ring_dm, dm])
                e_var = np.concatenate([ring_var, cv])
            else:
                e_dm, e_var = dm, cv
            g = c0 + 1 + np.arange(ncom)  # the commit counter after each commit
            kl = np.minimum(g, big_r)  # ring length after it
            pop = l0 + np.arange(ncom) - big_r  # index in e_* of the entry that leaves, if >= 0
            has_pop = (pop >= 0)[:, None]
            o_dm = np.where(has_pop, e_dm[np.maximum(pop, 0)], 0.0)  # -0.0 added: a no-op
            o_var = np.where(has_pop, e_var[np.maximum(pop, 0)], 0.0)
            # running sums s1 | s2 | sv side by side: rows +new, -oldest, +new, -oldest, ..
            # (adding -0.0 where nothing leaves is exact: x + -0.0 == x for every x)
            steps = np.empty((2 * ncom, 18))
            steps[0::2, :6], steps[0::2, 6:12], steps[0::2, 12:] = dm, dm * dm, cv
            steps[1::2, :6], steps[1::2, 6:12], steps[1::2, 12:] = -o_dm, -(o_dm * o_dm), -o_var
            run = np.empty((ncom, 18))
            fl = np.empty((ncom, 6))
            prev = np.concatenate([np.array(x) for x in self.sums])
            floors = np.array(self.floors)
            resets = np.nonzero(g % big_r == 0)[0].tolist()  # recomputed exactly there
            start = 0
            for stop in [*resets, ncom - 1]:
                if stop < start:
                    continue
                acc = np.concatenate([prev[None], steps[2 * start:2 * stop + 2]])
                run[start:stop + 1] = np.cumsum(acc, axis=0)[2::2]
                fl[start:stop + 1] = floors
                if resets and stop == resets[0]:
                    resets.pop(0)
                    lo = l0 + stop + 1 - big_r
                    exact = _recompute(e_dm[lo:lo + big_r], e_var[lo:lo + big_r])
                    run[stop] = exact[0] + exact[1] + exact[2]
                    floors = np.array(self._floors_of(exact[0], big_r))
                    fl[stop] = floors
                prev = run[stop]
                start = stop + 1
            s1, s2, sv = run[:, :6], run[:, 6:12], run[:, 12:]
            # _commit's tail, elementwise
            k_f = kl[:, None].astype(np.float64)
            mean_dm = s1 / k_f
            scatter = _pymax(s2 / k_f - mean_dm * mean_dm, 0.0)
            var_y = _pymax(sv / k_f + scatter, fl)
            r_c = anchor + mean_dm
            a_c = 1.0 / var_y
            with np.errstate(divide="ignore", invalid="ignore"):
                inflate = (1.0 + 2.0 * np.sqrt(2.0 / k_f)) * k_f / (k_f - 1.0)
                ab_c = 1.0 / (_pymax(scatter, self.noise.kappa * fl) * inflate)
            ok_r = kl >= MIN_REFERENCE_BLOCKS
            ok_ab = kl >= MIN_BLOCK_TEST_BLOCKS
        else:
            run = fl = r_c = var_y = a_c = ab_c = np.empty((0, 6))
            ok_r = ok_ab = np.zeros(0, dtype=bool)
        # the reference in force during block k: the newest commit that set it before block k
        before = np.clip(np.arange(nblk) - (big_t - p0), 0, ncom)  # commits before block k
        idx = np.arange(ncom)
        set_r = np.maximum.accumulate(np.where(ok_r, idx, -1)) if ncom else idx
        set_ab = np.maximum.accumulate(np.where(ok_ab, idx, -1)) if ncom else idx
        last_r = np.concatenate([[-1], set_r])[before]
        ab_from = np.concatenate([[-1], set_ab])[before]
        r_blk = np.vstack([r0, r_c])[last_r + 1]
        a_blk = np.vstack([a0, a_c])[last_r + 1]
        return _Commits(p0, ncom, cmu, cvar, e_dm, e_var, run, fl, r_c, var_y, a_c, ab_c,
                        set_r, set_ab, r_blk, a_blk, ab_from)

    def apply(self, com: _Commits, done: int) -> list[float] | None:
        """The state after the first ``done`` blocks of :meth:`update_many`; the block-test
        weights the last of their commits computed (None: none did)."""
        big_t, big_r = self.trim_blocks, self.reference_blocks
        p0, ncom = com.p0, com.ncom
        ncom_done = min(max(0, done - (big_t - p0)), ncom)
        self.pending = deque(zip(com.cmu[ncom_done:p0 + done].tolist(),
                                 com.cvar[ncom_done:p0 + done].tolist(), strict=True))
        if not ncom_done:
            return None
        c = ncom_done - 1
        hi = len(self.ring) + ncom_done
        lo = max(0, hi - big_r)
        self.ring.replace(com.e_dm[lo:hi], com.e_var[lo:hi])
        run = com.sums[c]
        self.sums = [run[:6].tolist(), run[6:12].tolist(), run[12:].tolist()]
        self.commits += ncom_done
        self.floors = com.floors[c].tolist()
        cr = int(com.set_r[c])
        if cr >= 0:
            self._set(com.r[cr].tolist(), com.s2[cr].tolist())
            self.r_var = None
        cab = int(com.set_ab[c])
        return com.a_block[cab].tolist() if cab >= 0 else None


# ----------------------------------------------------------------------------- block test


class BlockTest:
    """The block-mean test of a rest: sum_c (block mean_c - r_c)^2 w_c > gamma (chi-square,
    6 dof), with w the inverse scatter of the rest's block means (RestReference). Until this rest
    has its own, the previous rest's weights apply if the within-block noise is no more than
    PRIOR_NOISE_RATIO times what it was then (the same vibration environment).

    State: ``weights`` in force (None: no test), this rest's ``within`` noise, and the ``prior``
    (weights, within) of the newest rest that had its own.
    """

    def __init__(self, gamma: float):
        self.gamma = gamma
        self.weights: list[float] | None = None  # 1 / variance of a block mean at rest
        self.within = [0.0] * 6  # within-block noise of y measured when this rest was acquired
        self.prior: tuple[list[float], list[float]] | None = None  # (weights, within) of a rest

    def snapshot(self) -> dict:
        return {"weights": self.weights, "within": list(self.within), "prior": self.prior}

    def start(self, within: list[float]) -> None:
        """A rest was acquired with this within-block noise: the prior's weights if it fits."""
        self.within = within
        prior = self.prior
        same_noise = prior is not None and all(
            w <= PRIOR_NOISE_RATIO * pw for w, pw in zip(within, prior[1], strict=True))
        self.weights = list(prior[0]) if same_noise else None

    def clear(self) -> None:
        self.weights = None

    def learn(self, weights: list[float]) -> None:
        """Weights from this rest's own blocks: in force, and the prior of the next rests."""
        self.weights = weights
        self.prior = (weights, self.within)

    def fails(self, mu: list[float], r: list[float], forced: bool,
              fill_var: list[float] | None = None, r_var: list[float] | None = None) -> bool:
        """Does the block with these means (and forced flag) end the rest? fill_var: the
        variance the block's filled samples add to its mean (None: every sample arrived);
        r_var: the variance of r itself (None: r known exactly, RestReference.r_var).

        The statistic is (mu - r)^2 over the variance of the difference, the block mean's
        (1 / w) plus the fills' plus r's: independent terms add (r from other blocks)."""
        ab = self.weights
        if ab is None:
            return False
        if r_var is not None:
            fv = fill_var if fill_var is not None else [0.0] * 6
            fill_var = [v + u for v, u in zip(fv, r_var, strict=True)]
        if fill_var is None:
            stat = sum((m - rc) ** 2 * a for m, rc, a in zip(mu, r, ab, strict=True))
        else:
            stat = sum((m - rc) ** 2 / (1.0 / a + v)
                       for m, rc, a, v in zip(mu, r, ab, fill_var, strict=True))
        return stat > self.gamma or forced

    def screen_many(self, mu: np.ndarray, com: _Commits) -> np.ndarray:
        """(K,) False where :meth:`fails` surely says no for the K blocks of ``com`` (screened:
        Python's x ** 2 and x * x may differ in the last bit); forced blocks aside. The variance
        of r that fails() may add only lowers its statistic: the screen stays on the safe side."""
        nblk = mu.shape[0]
        ab0 = self.weights
        has_ab = com.ab_from >= 0 if ab0 is None else np.ones(nblk, dtype=bool)
        if not has_ab.any():
            return has_ab
        first = np.zeros(6) if ab0 is None else np.array(ab0)
        ab_blk = np.vstack([first, com.a_block])[com.ab_from + 1]
        dev = mu - com.r_blk
        t = dev * dev * ab_blk
        approx = t[:, 0] + t[:, 1] + t[:, 2] + t[:, 3] + t[:, 4] + t[:, 5]
        return has_ab & (approx > self.gamma * (1.0 - _SCREEN_SLACK))


# ----------------------------------------------------------------------------- configuration


@dataclass(frozen=True)
class DetectorConfig:
    """Detector parameters in samples, fixed once the stream's sample rate is known."""

    rate_hz: float
    half_window: int  # M: samples per boxcar; the trapezoid spans 2M - 1 samples
    block_len: int  # B: samples per block (noise and reference statistics, acquisition)
    settle_blocks: int  # J: quiet blocks needed to (re)acquire rest
    trim_blocks: int  # newest rest blocks kept out of the reference (edge trim)
    reference_blocks: int  # sliding window of rest blocks for r and s^2
    false_alarm: float  # per-sample probability of a false motion at rest (Gaussian noise)
    max_rate_rad_s: float  # |low-passed gyro| at rest stays below this (bias included)
    max_rate_jitter_rad_s: float  # rms of the gyro block means about their mean
    max_accel_jitter_m_s2: float  # rms of the specific-force block means about their mean
    gyro_lsb_rad_s: float = 0.0
    accel_lsb_m_s2: float = 0.0
    edge_trim_len: int = 0  # samples of a rest's edge trim (a settle ring may span a gap in it)

    @classmethod
    def for_rate(cls, rate_hz: float, d: DetectorSettings, *, gyro_lsb_rad_s: float = 0.0,
                 accel_lsb_m_s2: float = 0.0) -> DetectorConfig:
        """The durations (s) of ``[detector]`` as sample counts at ``rate_hz``."""
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"rate_hz must be finite and > 0, got {rate_hz!r}")
        m = min(MAX_HALF_WINDOW, max(1, round(0.5 * d.window_s * rate_hz)))
        b = min(MAX_BLOCK_LEN, max(4, round(d.block_s * rate_hz)))
        block_dur = b / rate_hz
        return cls(
            rate_hz=rate_hz,
            half_window=m,
            block_len=b,
            settle_blocks=max(2, math.ceil(d.settle_s / block_dur - 1e-9)),
            trim_blocks=max(0, math.ceil(d.edge_trim_s / block_dur - 1e-9)),
            reference_blocks=max(MIN_REFERENCE_BLOCKS, round(d.reference_s / block_dur)),
            false_alarm=d.false_alarm,
            max_rate_rad_s=math.radians(d.max_rate_deg_s),
            max_rate_jitter_rad_s=math.radians(d.max_jitter_deg_s),
            max_accel_jitter_m_s2=d.max_jitter_m_s2,
            gyro_lsb_rad_s=gyro_lsb_rad_s,
            accel_lsb_m_s2=accel_lsb_m_s2,
            edge_trim_len=max(0, round(d.edge_trim_s * rate_hz)),
        )
