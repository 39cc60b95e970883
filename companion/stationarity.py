"""Stationarity detection on an IMU stream: is the vehicle at rest, and from which sample on?

A streaming test of the GLRT/SHOE family (Skog et al., IEEE TBME 57(11) 2010) on low-passed gyro and
specific force against the rest mean, with thresholds taken from the noise measured at rest.

How it decides (all on the IMU's own sample clock; identical for any batch split):

* Each of the 6 channels (gyro x y z, accel x y z) is quantised to a fixed-point integer (quanta
  ``GYRO_QUANTUM_RAD_S``, ``ACCEL_QUANTUM_M_S2``, far below any sensor's noise) and low-passed by a
  trapezoid: two cascaded boxcars of M samples (``[detector] window_s`` in all), computed with exact
  integer running sums. Exact integers make the result independent of how the stream was cut into
  batches, and the cascade's 1/f^2 side lobes keep engine or rotor vibration (zero-mean, periodic)
  out of the low-passed signal y: a quasi-static vehicle is at rest.
* At rest (Skog's likelihood-ratio form with the noise replaced by what was measured):
  ``D_k = sum_c (y_c,k - r_c)^2 / s_c^2``, r = rest mean of y, s^2 = variance of y at rest (white
  noise, vibration leakage and quantisation together, measured over blocks of ``block_s``).
  The gyro part tests deviations from the rest mean, never |w|^2: for a navigation-grade gyro the
  Earth rate is larger than the per-sample noise. Motion is declared on the first sample with
  ``D_k > gamma``, gamma = chi-square(6 dof) quantile of ``false_alarm``: the decision is
  available on the sample that triggers it.
* Rest is (re)acquired at a block end when the last J blocks (``settle_s``) agree: the
  block means of y scatter no more than their within-block variance predicts (a chi-square test with
  6 (J - 1) dof, rejection probability ``SETTLE_REJECT_PROBABILITY`` at rest), the low-passed gyro
  stays below ``max_rate_deg_s`` and the block means of the low-passed gyro and specific
  force scatter by less than ``max_jitter_deg_s`` and ``max_jitter_m_s2`` rms
  (what the user still calls "at rest": a test that normalises itself would accept any steady
  motion under strong vibration). The within-block noise is the scatter about a straight line
  fitted per block, so a smooth motion (braking, a turn) does not pass for noise. That is the
  hysteresis: leaving rest takes one sample, entering it takes J quiet blocks.
* r and s^2 are then refined from the blocks of this rest older than the edge trim (a sliding
  ``reference_s``), so slow drift is followed and the onset of motion never enters them.
* A second, slower test runs at each block end at rest: the block mean of y against r, scaled by
  the measured scatter of the rest's block means (chi-square 6 dof, same false-alarm probability,
  inflated by 1 + 2 sqrt(2 / K) for a scatter known from only K blocks). Vibration that the short
  trapezoid cannot remove (aliased to a few Hz in a 50 Hz stream) averages out over a block, a
  sustained acceleration does not: the per-sample test stays fast, this one stays sensitive.
  Until the rest has MIN_BLOCK_TEST_BLOCKS blocks of its own, the scatter of the previous rest is
  used, if the within-block noise is no more than PRIOR_NOISE_RATIO times what it was then (same
  vibration environment): a block-mean variance cannot be learnt from one second of data.

How it is computed. :meth:`StationarityDetector.step` takes one sample and does the work of a
block when one completes (the live path). :meth:`StationarityDetector.process` takes arrays and
handles a run of complete blocks at once (replay): the block moments from exact integer sums and
correctly rounded quotients, the sliding reference as cumulative sums over the block moments, the
per-sample test bounded per block from the block's extremes, the acquisition test bounded from the
safe side on every window. Blocks where something may be decided (a transition, or a bound that
cannot rule one out) go through the same per-block code as step(); everything else is the same
arithmetic in the same order, so both give the same decisions and the same state, bit for bit.

Limits. Inertial sensors cannot see them: constant velocity looks exactly like rest, and a turn
steadier and slower than ``max_rate_deg_s`` passes the acquisition test (the estimator's
Earth-rate consistency check, companion.estimate, catches the latter). And in the first rest of a
run, strong vibration that the trapezoid passes (aliased below ~10 Hz) hides slow accelerations
from the per-sample test until the block test has its own scatter (MIN_BLOCK_TEST_BLOCKS blocks):
lengthen ``[detector] window_s`` (0.3 s) for such a vehicle.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from companion.settings import DetectorSettings

# Fixed-point quanta (powers of two, so scaling is exact) and clip limits. With at most
# MAX_HALF_WINDOW samples per boxcar, |trapezoid sum| <= M^2 * 2^38 <= 2^60 fits int64 with room
# for differences. 2.3e-10 rad/s and 9.3e-10 m/s^2 are ~1e4 below a navigation-grade IMU's noise.
GYRO_QUANTUM_RAD_S = 2.0**-32
ACCEL_QUANTUM_M_S2 = 2.0**-30
GYRO_CLIP_RAD_S = 64.0  # 3667 deg/s: beyond any IMU range; larger readings are motion
ACCEL_CLIP_M_S2 = 256.0  # 26 g
_GYRO_SCALE = 2.0**32
_ACCEL_SCALE = 2.0**30
MAX_HALF_WINDOW = 2048
MAX_BLOCK_LEN = 2048  # keeps the exact block moments within int64 (see block_moments)
INT16_SATURATION_LSB = 32766.5  # |x| >= 32767 LSB: the int16 field is clipped (MAVLINK.md)
SETTLE_REJECT_PROBABILITY = 1e-3  # chance that a true rest fails one acquisition test (retried)
MIN_REFERENCE_BLOCKS = 8  # rest blocks before r, s^2 come from the rest itself
MIN_BLOCK_TEST_BLOCKS = 64  # rest blocks before the block-mean test runs (its variance from them)
PRIOR_NOISE_RATIO = 2.0  # a previous rest's block scatter applies while the noise is within this
INITIAL_VARIANCE_INFLATION = 2.0  # s^2 from only J blocks is uncertain: be less sensitive at first
_QUANTA = (GYRO_QUANTUM_RAD_S,) * 3 + (ACCEL_QUANTUM_M_S2,) * 3
# Array path: runs of complete blocks are processed at once (see StationarityDetector._fast).
FAST_MIN_BLOCKS = 4  # fewer complete blocks in a batch: the per-block path is as cheap
FAST_MIN_HORIZON = 32  # blocks looked ahead at first and after a decision, doubling after each
FAST_MAX_HORIZON = 2048  # and at most (memory: 6 x 2048 x block_len values per array)
_EXACT_LIMIT = 2**52  # |y| below this: the vectorised block moments are exact (_round_div)
_POW2 = np.left_shift(1, np.arange(63, dtype=np.int64))  # 2^0 .. 2^62, for bit lengths
# Screening bounds of the vectorised acquisition test (StationarityDetector._moving_fast): a
# relative slack far above float64 round-off, and the error of the approximate line-fit variance.
_SCREEN_SLACK = 1e-9
_LINE_VAR_ERROR = 2.0**-40  # times the block's plain variance (the error is below 2^-48 of it)


# ----------------------------------------------------------------------------- chi-square


def _gamma_q(a: float, x: float) -> float:
    """Regularised upper incomplete gamma Q(a, x) (Numerical Recipes 3rd ed., sec. 6.2)."""
    if x <= 0.0:
        return 1.0
    log_prefix = -x + a * math.log(x) - math.lgamma(a)
    if x < a + 1.0:  # series for P(a, x)
        ap, term = a, 1.0 / a
        total = term
        for _ in range(10000):
            ap += 1.0
            term *= x / ap
            total += term
            if abs(term) < abs(total) * 1e-16:
                break
        return max(0.0, 1.0 - total * math.exp(log_prefix))
    tiny = 1e-300  # modified Lentz continued fraction for Q(a, x)
    b = x + 1.0 - a
    c = 1.0 / tiny
    d = 1.0 / b
    h = d
    for i in range(1, 10000):
        an = -i * (i - a)
        b += 2.0
        d = an * d + b
        d = tiny if abs(d) < tiny else d
        c = b + an / c
        c = tiny if abs(c) < tiny else c
        d = 1.0 / d
        delta = d * c
        h *= delta
        if abs(delta - 1.0) < 1e-16:
            break
    return math.exp(log_prefix) * h


def chi2_sf(x: float, dof: int) -> float:
    """P(X > x) for a chi-square variable with ``dof`` degrees of freedom."""
    if dof < 1:
        raise ValueError(f"dof must be >= 1, got {dof}")
    return _gamma_q(0.5 * dof, 0.5 * x)


def chi2_isf(p: float, dof: int) -> float:
    """The x with P(X > x) = p for chi-square(dof), p in (0, 1); bisection to 1e-12 relative."""
    if not 0.0 < p < 1.0:
        raise ValueError(f"probability must be in (0, 1), got {p!r}")
    lo, hi = 0.0, max(2.0 * dof, 1.0)
    while chi2_sf(hi, dof) > p:
        lo, hi = hi, 2.0 * hi
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if chi2_sf(mid, dof) > p:
            lo = mid
        else:
            hi = mid
        if hi - lo <= 1e-12 * hi:
            break
    return 0.5 * (lo + hi)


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
        )


class Transition(NamedTuple):
    """A decision of the detector. Indices count samples since the detector was created.

    kind: "rest" (rest acquired at ``index``; the rest began at ``onset_index``), "moving" (the
    first verdict after start-up is "not at rest"), "motion" (a rest ended: ``index`` is the first
    moving sample, the one that triggered the decision).
    """

    kind: str
    index: int
    onset_index: int


# ----------------------------------------------------------------------------- building blocks


def trapezoid_weights(half_window: int) -> np.ndarray:
    """Taps of two cascaded boxcars of M samples: 1, 2, .., M, .., 2, 1 (sum M^2)."""
    m = half_window
    return np.convolve(np.ones(m), np.ones(m))


def quantize(omega_b_rad_s: np.ndarray, f_b_m_s2: np.ndarray, gyro_lsb_rad_s: float = 0.0,
             accel_lsb_m_s2: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Fixed-point channels, channel-major (6, n) int64, and a per-sample "forced motion" flag.

    Forced: a reading beyond the clip limits, or an int16 field at saturation (|x| >= 32767 LSB).
    Truncation toward zero, exactly as ``int(x * 2**k)`` does for one sample.
    """
    w = np.asarray(omega_b_rad_s, dtype=np.float64)
    f = np.asarray(f_b_m_s2, dtype=np.float64)
    n = w.shape[0]
    x = np.empty((6, n))  # channel-major: the reductions below run over 6 long rows
    x[:3] = w.T
    x[3:] = f.T
    sat_g = INT16_SATURATION_LSB * gyro_lsb_rad_s if gyro_lsb_rad_s > 0.0 else math.inf
    sat_a = INT16_SATURATION_LSB * accel_lsb_m_s2 if accel_lsb_m_s2 > 0.0 else math.inf
    # screen: the largest magnitudes (4 reductions) tell whether any sample can be forced at all
    big_g = max(float(x[:3].max()), -float(x[:3].min())) if n else 0.0
    big_a = max(float(x[3:].max()), -float(x[3:].min())) if n else 0.0
    if big_g <= GYRO_CLIP_RAD_S and big_g < sat_g and big_a <= ACCEL_CLIP_M_S2 and big_a < sat_a:
        forced = np.zeros(n, dtype=bool)
    else:
        ax = np.abs(x)
        over_g, over_a = ax[:3] > GYRO_CLIP_RAD_S, ax[3:] > ACCEL_CLIP_M_S2
        forced = over_g.any(axis=0) | over_a.any(axis=0) | (ax[:3] >= sat_g).any(axis=0)
        forced |= (ax[3:] >= sat_a).any(axis=0)
        np.clip(x[:3], -GYRO_CLIP_RAD_S, GYRO_CLIP_RAD_S, out=x[:3])
        np.clip(x[3:], -ACCEL_CLIP_M_S2, ACCEL_CLIP_M_S2, out=x[3:])
    x[:3] *= _GYRO_SCALE  # powers of two: exact
    x[3:] *= _ACCEL_SCALE
    return x.astype(np.int64), forced


def block_moments(y_block: np.ndarray) -> tuple[list[float], list[float], list[float]]:
    """Per-channel mean, variance and variance about a straight-line fit of an int64 (6, b) block.

    Offsets from the first sample are shifted right so that |z| < 2^20, then sum z, sum z^2 and
    sum k z are exact in int64 (b <= 2048): the results depend only on the values, never on
    summation order. The shift drops detail below 2^-20 of the block's own range. The detrended
    variance is the least-squares residual RSS / b = (Syy - Sxy^2 / Sxx) / b.
    """
    b = y_block.shape[1]
    z = y_block - y_block[:, :1]
    spans = np.abs(z).max(axis=1).tolist()
    shifts = [max(0, int(s).bit_length() - 20) for s in spans]
    if any(shifts):
        z = z >> np.asarray(shifts, dtype=np.int64)[:, None]
    s1 = z.sum(axis=1).tolist()
    s2 = np.einsum("ij,ij->i", z, z).tolist()
    sk = (z @ np.arange(b, dtype=np.int64)).tolist()
    k1 = b * (b - 1) // 2  # sum k, sum k^2 over k = 0..b-1
    k2 = (b - 1) * b * (2 * b - 1) // 6
    sxx = b * k2 - k1 * k1
    y0 = y_block[:, 0].tolist()
    means, variances, detrended = [], [], []
    for c in range(y_block.shape[0]):
        scale2 = 1 << (2 * shifts[c])
        syy = s2[c] * b - s1[c] * s1[c]  # b^2 * variance, exact
        sxy = sk[c] * b - k1 * s1[c]
        means.append((y0[c] * b + s1[c] * (1 << shifts[c])) / b)
        variances.append(syy * scale2 / (b * b))
        detrended.append(max(0.0, syy - sxy * sxy / sxx) * scale2 / (b * b) if sxx else 0.0)
    return means, variances, detrended


def _round_div(q: np.ndarray, rem: np.ndarray, d: int) -> np.ndarray:
    """The float64 nearest to q + rem / d (ties to even), as Python's int / int rounds it.

    q int64 with |q| < 2^53, 0 <= rem < d <= 2^22. Small |q| (< 2^52 / d): the numerator
    q d + rem is below 2^53, exact in float64, and one IEEE division rounds it correctly. Larger
    |q|: the result is >= 2^51 / d in magnitude, so the rounding boundaries near it (midpoints
    between doubles) are multiples of 2^-p with 2^p <= 8 d. rem / d is either one of them (then
    fl(rem / d) is exact) or at least 1 / (d 2^p) >= 2^-47 away from all, while fl(rem / d) is
    within 2^-54 of it: q + fl(rem / d), rounded once, is on the same side of every boundary.
    """
    small = np.abs(q) < (1 << 52) // d
    exact = np.where(small, q, 0) * d + rem
    big = q.astype(np.float64) + rem.astype(np.float64) / d
    return np.where(small, exact.astype(np.float64) / d, big)


def _sum_channels(terms: list[np.ndarray]) -> np.ndarray:
    """terms[0] + terms[1], then += terms[2] .. terms[5]: the order of _statistic and step()."""
    out = terms[0] + terms[1]
    for t in terms[2:]:
        out += t
    return out


class _ManyMoments(NamedTuple):
    """Per block and channel, (K, 6) each: see :func:`block_moments_many`."""

    mean: np.ndarray
    var: np.ndarray
    var_line: np.ndarray | None  # approximate; None when not asked for
    y_min: np.ndarray  # int64: smallest and largest y of the block
    y_max: np.ndarray


def _moments_many(y_blocks: np.ndarray, line: bool) -> _ManyMoments | None:
    """:func:`block_moments_many`, plus each block's y range; the line fit only if ``line``."""
    b = y_blocks.shape[2]
    y0 = y_blocks[:, :, 0]
    y_max = y_blocks.max(axis=2)
    y_min = y_blocks.min(axis=2)
    if y0.size and max(int(y_max.max()), -int(y_min.min())) >= _EXACT_LIMIT:
        return None
    span = np.maximum(y_max - y0, y0 - y_min)  # max |y - y0|
    z = y_blocks - y0[:, :, None]
    sh = np.searchsorted(_POW2, span, side="right") - 20  # bit_length(span) - 20
    np.maximum(sh, 0, out=sh)
    if sh.any():
        z >>= sh[:, :, None]
    s1 = z.sum(axis=2)
    s2 = np.einsum("ckb,ckb->ck", z, z)
    # mean = (y0 b + s1 2^sh) / b without the (possibly > 2^63) numerator: q + rem / b
    q1 = s1 // b
    rp = (s1 - q1 * b) << sh
    q2 = rp // b
    mean = _round_div(y0 + (q1 << sh) + q2, rp - q2 * b, b)
    syy = s2 * b - s1 * s1
    b2 = b * b
    var = np.ldexp(_round_div(syy // b2, syy % b2, b2), 2 * sh)
    var_line = None
    if line:
        sk = z @ np.arange(b, dtype=np.int64)
        k1 = b * (b - 1) // 2
        k2 = (b - 1) * b * (2 * b - 1) // 6
        sxx = b * k2 - k1 * k1
        sxy = (sk * b - k1 * s1).astype(np.float64)
        fit = syy.astype(np.float64) - sxy * sxy / sxx
        var_line = (np.ldexp(np.maximum(fit, 0.0), 2 * sh) / b2).T
    return _ManyMoments(mean.T, var.T, var_line, y_min.T, y_max.T)


def block_moments_many(y_blocks: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """:func:`block_moments` of K blocks at once: y_blocks int64 (6, K, b) -> three (K, 6) arrays.

    Mean and variance are bit for bit those of :func:`block_moments` (the same integer sums, then
    the correctly rounded quotients through :func:`_round_div`). The third, the variance about the
    line, is approximate: within 2^-48 of the block's plain variance of the exact value (it feeds
    only the screening of acquisition tests, which are then repeated exactly). None when some
    |y| >= 2^52, beyond the exact range (then use block_moments).
    """
    m = _moments_many(y_blocks, True)
    return None if m is None else (m.mean, m.var, m.var_line)


def _pymax(x: np.ndarray, y) -> np.ndarray:
    """Elementwise Python ``max(x, y)`` (x unless y > x), signed zeros included."""
    return np.where(y > x, y, x)


class _Ring:
    """The reference ring: the newest ``cap`` committed rest blocks, a circular (cap, 6) buffer.

    Per entry: dm = block mean of y - anchor, and the block's variance. Arrays, so that the
    array path reads and rewrites it without converting Python lists.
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


class LowPass:
    """Trapezoid low-pass of 6 integer channels: two cascaded boxcars of M samples, exact.

    Recursion (difference of the two boxcars): S_k = S_(k-1) + x_k - 2 x_(k-M) + x_(k-2M),
    T_k = T_(k-1) + S_k, so T_k = sum_j w_j x_(k-j) with the taps of :func:`trapezoid_weights`.
    The first 2M - 2 outputs see zeros before the start (warm-up).
    """

    def __init__(self, half_window: int):
        if not 1 <= half_window <= MAX_HALF_WINDOW:
            raise ValueError(f"half_window must be in [1, {MAX_HALF_WINDOW}], got {half_window}")
        self.half_window = half_window
        self._hist: list[tuple[int, ...]] = [(0,) * 6] * (2 * half_window)  # ring, oldest at _pos
        self._pos = 0
        self._st = [0] * 12  # S (6), then T (6)

    def run(self, v: np.ndarray) -> np.ndarray:
        """Filter a (6, n) int64 block; returns T (6, n) int64 and keeps the state."""
        m, n = self.half_window, v.shape[1]
        if n == 0:
            return np.empty((6, 0), dtype=np.int64)
        hist = np.asarray(self._hist[self._pos:] + self._hist[:self._pos], dtype=np.int64)
        x = np.concatenate([hist.T, v], axis=1)
        s = x[:, 2 * m:] - x[:, m:m + n]  # exact integers: the order of the terms is free
        s -= x[:, m:m + n]
        s += x[:, :n]
        np.cumsum(s, axis=1, out=s)
        s += np.asarray(self._st[:6], dtype=np.int64)[:, None]
        t = np.cumsum(s, axis=1)
        t += np.asarray(self._st[6:], dtype=np.int64)[:, None]
        self._hist = [tuple(r) for r in x[:, n:].T.tolist()]
        self._pos = 0
        self._st = s[:, -1].tolist() + t[:, -1].tolist()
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


# ----------------------------------------------------------------------------- the detector


class StationarityDetector:
    """Streaming rest/motion decisions; feed it with :meth:`process` (arrays) or :meth:`step`.

    Both entry points run the same arithmetic (exact integers up to the per-sample float test,
    which is written out in the same order in both), so any mix of them on any batch split gives
    the same decisions, bit for bit. :meth:`process` vectorises runs of uneventful blocks (module
    docstring, "How it is computed"); its cost per sample is well below a microsecond.
    """

    def __init__(self, cfg: DetectorConfig):
        self.cfg = cfg
        m = cfg.half_window
        self._lowpass = LowPass(m)
        self._w = trapezoid_weights(m)
        self._w2 = float(np.sum(self._w**2))  # Var(T) / Var(x) for white x (q units)
        self._delay = 2 * m - 2  # the trapezoid's window, less one sample
        self._first_valid = self._delay  # first sample whose trapezoid window is full
        # kappa: Var(block mean of y) / Var(y) for white input (Bartlett: sum of the
        # autocorrelation of the taps over the block, e.g. Priestley, Spectral Analysis, 5.3)
        self._kappa, self._kappa_line = self._white_fractions(cfg.block_len)
        self._gamma = chi2_isf(cfg.false_alarm, 6)
        self._gamma_block = self._gamma
        self._q_settle = chi2_isf(SETTLE_REJECT_PROBABILITY, 6 * (cfg.settle_blocks - 1))
        self._to_si = [q / (m * m) for q in _QUANTA]  # trapezoid sum -> physical units
        self._lsb = (cfg.gyro_lsb_rad_s,) * 3 + (cfg.accel_lsb_m_s2,) * 3
        # 0.0 = float fields, no saturation test
        self._sat_gyro = INT16_SATURATION_LSB * cfg.gyro_lsb_rad_s
        self._sat_accel = INT16_SATURATION_LSB * cfg.accel_lsb_m_s2
        self.state = "waiting"
        self.n = 0  # samples seen
        self.forced_count = 0  # samples forced to "motion" (saturated or beyond the clip limits)
        self._blk_arrays: list[np.ndarray] = []
        self._blk_rows: list[tuple[int, ...]] = []
        self._blk_len = 0
        self._blk_forced = False
        self._acq: deque = deque(maxlen=cfg.settle_blocks)
        self._pending: deque = deque()
        self._ring = _Ring(cfg.reference_blocks)
        self._anchor = [0.0] * 6
        self._sums = [[0.0] * 6 for _ in range(3)]  # sum(mu - anchor), sum((mu - anchor)^2), sum v
        self._commits = 0
        self.r = [0.0] * 6  # rest mean of y (trapezoid-sum units)
        self.a = [0.0] * 6  # 1 / s^2
        self.s2 = [math.inf] * 6
        self._r_col = np.zeros((6, 1))  # r and a as columns for the array path
        self._a_col = np.zeros((6, 1))
        self._floors = [0.0] * 6
        self._a_block: list[float] | None = None  # 1 / variance of a block mean at rest
        self._prior: tuple[list[float], list[float]] | None = None  # (a_block, within) of a rest
        self._within = [0.0] * 6  # within-block noise of y measured when this rest was acquired
        self._horizon = FAST_MIN_HORIZON  # blocks the array path looks ahead (speed only)

    def _white_fractions(self, b: int) -> tuple[float, float]:
        """For white input: Var(block mean of y) / Var(y), and the share of Var(y) a straight
        line fitted per block absorbs, tr(P R) / b (P: projector on {1, k}; R: correlation of
        y from the taps; e.g. Priestley, Spectral Analysis and Time Series, sec. 5.3)."""
        w = self._w
        rho = np.correlate(w, w, mode="full") / self._w2  # lags -(2M-2) .. 2M-2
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

    # ------------------------------------------------------------------ public views

    @property
    def gamma(self) -> float:
        return self._gamma

    def rest_mean_si(self) -> np.ndarray:
        """Rest mean of the low-passed (gyro rad/s, accel m/s^2), 6 values; valid at rest."""
        return np.array([r * k for r, k in zip(self.r, self._to_si, strict=True)])

    def rest_sigma_si(self) -> np.ndarray:
        """1-sigma of the low-passed signal at rest per channel (the test's noise scale)."""
        return np.array([math.sqrt(s) * k for s, k in zip(self.s2, self._to_si, strict=True)])

    # ------------------------------------------------------------------ array path

    def process(self, omega_b_rad_s: np.ndarray, f_b_m_s2: np.ndarray) -> list[Transition]:
        """Run the detector over (n, 3) arrays (rad/s, m/s^2); returns the transitions in order."""
        v, forced = quantize(omega_b_rad_s, f_b_m_s2, self.cfg.gyro_lsb_rad_s,
                             self.cfg.accel_lsb_m_s2)
        self.forced_count += int(np.count_nonzero(forced))
        y = self._lowpass.run(v)
        out: list[Transition] = []
        n, i = y.shape[1], 0
        if self.n < self._first_valid:
            i = min(self._first_valid - self.n, n)
            self.n += i
        cfg = self.cfg
        b = cfg.block_len
        per_block_until = 0
        while i < n:
            if (self._blk_len == 0 and self.state != "waiting" and i >= per_block_until
                    and n - i >= FAST_MIN_BLOCKS * b):
                k = min((n - i) // b, self._horizon)
                done = self._fast(y, forced, i, k)
                if done is None:  # beyond the exact range: these blocks one by one
                    per_block_until = i + k * b
                    continue
                i += done * b
                if done == k:
                    if k == self._horizon:
                        self._horizon = min(2 * k, FAST_MAX_HORIZON)
                    continue
                self._horizon = FAST_MIN_HORIZON  # block i may decide: the per-block path
            stop = min(n, i + cfg.block_len - self._blk_len)
            seg, fseg = y[:, i:stop], forced[i:stop]
            if self.state == "rest":
                bad = self._statistic(seg) > self._gamma
                bad |= fseg
                if bad.any():
                    j = int(np.argmax(bad))
                    self._append_array(seg[:, :j + 1], bool(fseg[:j + 1].any()))
                    idx = self.n + j
                    self.n = idx + 1
                    self._enter_motion()
                    out.append(Transition("motion", idx, idx))
                    if self._blk_len == cfg.block_len:
                        self._finish_block()  # cannot decide again: the settle ring is empty
                    i += j + 1
                    continue
            self._append_array(seg, bool(fseg.any()))
            self.n += stop - i
            i = stop
            if self._blk_len == cfg.block_len:
                tr = self._finish_block()
                if tr is not None:
                    out.append(tr)
        return out

    # ------------------------------------------------------------------ runs of whole blocks

    def _fast(self, y: np.ndarray, forced: np.ndarray, i: int, k: int) -> int | None:
        """Blocks i .. i + k B of the batch (block-aligned, state rest or moving), all at once.

        Returns how many leading blocks were decided "nothing happens" and applied, with the
        state left exactly as the per-block path leaves it; the next block, if any, may hold a
        decision and goes through the per-block path. None: values beyond the exact range.
        """
        b = self.cfg.block_len
        y3 = y[:, i:i + k * b].reshape(6, k, b)
        rest = self.state == "rest"
        m = _moments_many(y3, not rest)
        if m is None:
            return None
        f2 = forced[i:i + k * b].reshape(k, b)
        if rest:
            done = self._rest_fast(m, y3, f2)
        else:
            done = self._moving_fast(y3, m.mean, m.var, m.var_line, f2.any(axis=1))
        self.n += done * b
        return done

    def _rest_fast(self, m: _ManyMoments, y3: np.ndarray, forced: np.ndarray) -> int:
        """Rest: the commits of _finish_block/_commit for K blocks as array recurrences.

        Every float operation is the per-block path's, in its order: running sums as cumulative
        sums over interleaved (+new, -oldest) terms (np.cumsum adds strictly left to right), the
        exact recomputation every R commits by the same code (_recompute), then r, s^2, 1/s^2
        and the block-test weights per commit, elementwise. Each block is tested against the
        reference in force during it. The first block that holds a sample above gamma, or whose
        block test might trigger (screened: Python's x ** 2 and x * x may differ in the last
        bit), is left to the per-block path; the state is that after the block before it.
        """
        cfg = self.cfg
        mu, var = m.mean, m.var
        nblk = mu.shape[0]
        big_t, big_r = cfg.trim_blocks, cfg.reference_blocks
        anchor = np.array(self._anchor)
        p0 = len(self._pending)
        cmu, cvar = mu, var
        if p0:
            cmu = np.concatenate([np.array([e[0] for e in self._pending]), mu])
            cvar = np.concatenate([np.array([e[1] for e in self._pending]), var])
        ncom = max(0, p0 + nblk - big_t)  # commit c ends block c + big_t - p0 of this run
        c0, l0 = self._commits, len(self._ring)
        ring_dm, ring_var = self._ring.ordered()
        r0, a0, ab0 = np.array(self.r), np.array(self.a), self._a_block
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
            prev = np.concatenate([np.array(x) for x in self._sums])
            floors = np.array(self._floors)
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
                    exact = self._recompute(e_dm[lo:lo + big_r], e_var[lo:lo + big_r])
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
                ab_c = 1.0 / (_pymax(scatter, self._kappa * fl) * inflate)
            ok_r = kl >= MIN_REFERENCE_BLOCKS
            ok_ab = kl >= MIN_BLOCK_TEST_BLOCKS
        else:
            r_c = a_c = ab_c = np.empty((0, 6))
            ok_r = ok_ab = np.zeros(0, dtype=bool)
        # the reference in force during block k: the newest commit that set it before block k
        before = np.clip(np.arange(nblk) - (big_t - p0), 0, ncom)  # commits before block k
        idx = np.arange(ncom)
        last_r_all = np.maximum.accumulate(np.where(ok_r, idx, -1)) if ncom else idx
        last_ab_all = np.maximum.accumulate(np.where(ok_ab, idx, -1)) if ncom else idx
        last_r = np.concatenate([[-1], last_r_all])[before]
        last_ab = np.concatenate([[-1], last_ab_all])[before]
        r_blk = np.vstack([r0, r_c])[last_r + 1]
        a_blk = np.vstack([a0, a_c])[last_r + 1]
        # Per-sample statistic. Every step of it (int -> float, - r, squaring, * a >= 0, adding
        # non-negative terms) is monotone in floating point, so evaluated at the block's y_min or
        # y_max per channel it bounds every sample of the block: only blocks whose bound exceeds
        # gamma need the per-sample evaluation (a few per thousand at rest).
        terms = []
        for c in range(6):
            hi = m.y_max[:, c] - r_blk[:, c]  # int64 - float64: the cast of astype, then -
            lo = m.y_min[:, c] - r_blk[:, c]
            hi *= hi
            lo *= lo
            terms.append(_pymax(hi, lo) * a_blk[:, c])
        bound = _sum_channels(terms)
        event = forced.any(axis=1)
        check = np.nonzero((bound > self._gamma) & ~event)[0]
        if check.size:
            stat = self._block_statistic(y3[:, check], r_blk[check], a_blk[check])
            event[check] = (stat > self._gamma).any(axis=1)
        # block test at each block end, with the reference before that block's commit
        has_ab = last_ab >= 0 if ab0 is None else np.ones(nblk, dtype=bool)
        if has_ab.any():
            ab_blk = np.vstack([np.zeros(6) if ab0 is None else np.array(ab0), ab_c])[last_ab + 1]
            dev = mu - r_blk
            t = dev * dev * ab_blk
            approx = t[:, 0] + t[:, 1] + t[:, 2] + t[:, 3] + t[:, 4] + t[:, 5]
            event |= has_ab & (approx > self._gamma_block * (1.0 - _SCREEN_SLACK))
        done = int(np.argmax(event)) if event.any() else nblk
        # the state after block done - 1
        ncom_done = min(max(0, done - (big_t - p0)), ncom)
        self._pending = deque(zip(cmu[ncom_done:p0 + done].tolist(),
                                  cvar[ncom_done:p0 + done].tolist(), strict=True))
        if ncom_done:
            c = ncom_done - 1
            hi = l0 + ncom_done
            lo = max(0, hi - big_r)
            self._ring.replace(e_dm[lo:hi], e_var[lo:hi])
            self._sums = [s1[c].tolist(), s2[c].tolist(), sv[c].tolist()]
            self._commits = c0 + ncom_done
            self._floors = fl[c].tolist()
            cr = int(last_r_all[c])
            if cr >= 0:
                self._set_reference(r_c[cr].tolist(), var_y[cr].tolist())
            cab = int(last_ab_all[c])
            if cab >= 0:
                self._a_block = ab_c[cab].tolist()
                self._prior = (self._a_block, self._within)
        return done

    @staticmethod
    def _block_statistic(y3: np.ndarray, r: np.ndarray, a: np.ndarray) -> np.ndarray:
        """The per-sample statistic of blocks (6, K, B) under their own r, a (K, 6): the
        operations of _statistic in its order, one channel at a time."""
        terms = []
        for c in range(6):
            d = y3[c] - r[:, c:c + 1]  # int64 - float64: the cast of astype, then -
            d *= d
            d *= a[:, c:c + 1]
            terms.append(d)
        return _sum_channels(terms)

    def _moving_fast(self, y3: np.ndarray, mu: np.ndarray, var: np.ndarray,
                     var_line: np.ndarray, forced: np.ndarray) -> int:
        """Not at rest: skip the blocks whose acquisition test surely fails.

        The test of :meth:`_try_acquire` on every window of J blocks is bounded from the safe
        side (within-block noise from above, deviations from below, relative slack for the
        rest) so that a window it rejects is rejected by the exact test too. The first window
        it cannot reject ends the run; the settle ring is rebuilt from exact block moments.
        """
        cfg = self.cfg
        nj = cfg.settle_blocks
        nblk = mu.shape[0]
        a0 = len(self._acq)
        old = list(self._acq)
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
            maybe = self._screen_acquire(mu[win], var[win], var_line[win], forced[win])
            if maybe.any():
                done = first + int(np.argmax(maybe))
        # the settle ring after block done - 1, from exact moments
        entries = old[max(0, a0 + done - nj):]
        for k in range(max(0, done - nj), done):
            entries.append((*block_moments(y3[:, k, :]), bool(forced[a0 + k])))
        self._acq = deque(entries[-nj:], maxlen=nj)
        return done

    def _screen_acquire(self, mu: np.ndarray, var: np.ndarray, var_line: np.ndarray,
                        forced: np.ndarray) -> np.ndarray:
        """For windows (W, J, 6): False where _try_acquire surely returns False."""
        cfg = self.cfg
        nj = mu.shape[1]
        lo, hi = 1.0 - _SCREEN_SLACK, 1.0 + _SCREEN_SLACK
        r = mu.sum(axis=1) / nj
        # |r_exact - r| (any summation order) and the subtraction's rounding stay below this
        delta = nj * 2.0**-45 * np.abs(mu).max(axis=1)
        dev = np.maximum(np.abs(mu - r[:, None]) - delta[:, None], 0.0)
        dev2 = dev * dev
        scatter = dev2.sum(axis=1) / nj
        k_g, k_a = self._to_si[0], self._to_si[3]
        fail = forced.any(axis=1)
        fail |= np.sqrt((r[:, :3] ** 2).sum(axis=1)) * k_g * lo > cfg.max_rate_rad_s
        fail |= np.sqrt(scatter[:, :3].sum(axis=1)) * k_g * lo > cfg.max_rate_jitter_rad_s
        fail |= np.sqrt(scatter[:, 3:].sum(axis=1)) * k_a * lo > cfg.max_accel_jitter_m_s2
        noise = (var_line.sum(axis=1) + _LINE_VAR_ERROR * var.sum(axis=1)) / nj
        within = np.maximum(noise / (1.0 - self._kappa_line),
                            self._floor_many(np.abs(r) + delta)) * hi
        q = (dev2 / (self._kappa * within[:, None])).sum(axis=(1, 2))
        fail |= q * lo > self._q_settle
        return ~fail

    def _statistic(self, y: np.ndarray) -> np.ndarray:
        # the same operations in the same order as step(): ((d*d)*a) per channel, then summed
        # channel 0, 1, .., 5 left to right, so both paths agree to the last bit. y is int64:
        # numpy converts it to float64 as int - float does in step()
        d = y - self._r_col
        return _sum_channels(list(d * d * self._a_col))

    def _append_array(self, seg: np.ndarray, forced: bool) -> None:
        if self._blk_rows:
            self._blk_arrays.append(np.asarray(self._blk_rows, dtype=np.int64).T)
            self._blk_rows = []
        self._blk_arrays.append(seg)
        self._blk_len += seg.shape[1]
        self._blk_forced = self._blk_forced or forced

    # ------------------------------------------------------------------ per-sample path

    def step(self, w0: float, w1: float, w2: float, f0: float, f1: float,
             f2: float) -> Transition | None:
        """One sample (rad/s, m/s^2): the same decision :meth:`process` makes for it.

        The quantiser, the trapezoid (LowPass.step) and the test are written out inline: this is
        the live path, one call per IMU sample.
        """
        forced = False
        if self._sat_gyro and (abs(w0) >= self._sat_gyro or abs(w1) >= self._sat_gyro
                               or abs(w2) >= self._sat_gyro):
            forced = True
        if self._sat_accel and (abs(f0) >= self._sat_accel or abs(f1) >= self._sat_accel
                                or abs(f2) >= self._sat_accel):
            forced = True
        cg, ca = GYRO_CLIP_RAD_S, ACCEL_CLIP_M_S2
        if not (-cg <= w0 <= cg and -cg <= w1 <= cg and -cg <= w2 <= cg
                and -ca <= f0 <= ca and -ca <= f1 <= ca and -ca <= f2 <= ca):
            forced = True
            w0, w1, w2 = (min(max(x, -cg), cg) for x in (w0, w1, w2))
            f0, f1, f2 = (min(max(x, -ca), ca) for x in (f0, f1, f2))
        v0, v1, v2 = int(w0 * _GYRO_SCALE), int(w1 * _GYRO_SCALE), int(w2 * _GYRO_SCALE)
        v3, v4, v5 = int(f0 * _ACCEL_SCALE), int(f1 * _ACCEL_SCALE), int(f2 * _ACCEL_SCALE)
        y0, y1, y2, y3, y4, y5 = self._lowpass.step(v0, v1, v2, v3, v4, v5)
        idx = self.n
        self.n = idx + 1
        if forced:
            self.forced_count += 1
        if idx < self._first_valid:
            return None
        self._blk_rows.append((y0, y1, y2, y3, y4, y5))
        self._blk_len += 1
        if forced:
            self._blk_forced = True
        tr = None
        if self.state == "rest":
            r, a = self.r, self.a
            d = y0 - r[0]
            stat = d * d * a[0]
            d = y1 - r[1]
            stat = stat + d * d * a[1]
            d = y2 - r[2]
            stat += d * d * a[2]
            d = y3 - r[3]
            stat += d * d * a[3]
            d = y4 - r[4]
            stat += d * d * a[4]
            d = y5 - r[5]
            stat += d * d * a[5]
            if stat > self._gamma or forced:
                self._enter_motion()
                tr = Transition("motion", idx, idx)
        if self._blk_len == self.cfg.block_len:
            tr2 = self._finish_block()
            return tr if tr is not None else tr2
        return tr

    # ------------------------------------------------------------------ shared decisions

    def snapshot(self) -> dict:
        """Everything a later decision depends on, by name, as plain values: the per-sample and
        the array path must leave the same (tests/test_stationarity.py compares them)."""
        return {
            "state": self.state, "n": self.n, "first_valid": self._first_valid,
            "forced_count": self.forced_count, "lowpass": list(self._lowpass._st),
            "block_len": self._blk_len, "settle_ring": list(self._acq),
            "r": list(self.r), "a": list(self.a), "s2": list(self.s2), "anchor": list(self._anchor),
            "floors": list(self._floors), "within": list(self._within),
            "reference_ring": [x.tolist() for x in self._ring.ordered()],
            "reference_sums": self._sums, "commits": self._commits, "pending": list(self._pending),
            "block_test": self._a_block, "prior": self._prior,
        }

    def resume(self) -> None:
        """The stream goes on after a gap of lost samples: the low-pass starts afresh (its window
        would join the two sides), the rest and its statistics are kept, and the next 2M - 2
        samples only fill the window (no decision, nothing in the blocks)."""
        self._lowpass = LowPass(self.cfg.half_window)
        self._first_valid = self.n + self._delay

    def restart(self) -> None:
        """Forget the rest: acquire it afresh from the next blocks (the vehicle may have moved
        while the stream was silent)."""
        self._enter_motion()

    def _enter_motion(self) -> None:
        self.state = "moving"
        self._acq.clear()
        self._pending.clear()
        self._ring.clear()
        self._a_block = None

    def _finish_block(self) -> Transition | None:
        if self._blk_rows:
            self._blk_arrays.append(np.asarray(self._blk_rows, dtype=np.int64).T)
        block = (self._blk_arrays[0] if len(self._blk_arrays) == 1
                 else np.concatenate(self._blk_arrays, axis=1))
        forced = self._blk_forced
        self._blk_arrays, self._blk_rows, self._blk_len, self._blk_forced = [], [], 0, False
        mu, var, var_line = block_moments(block)
        if self.state == "rest":
            ab = self._a_block
            if ab is not None:
                r = self.r
                stat = sum((m - rc) ** 2 * a for m, rc, a in zip(mu, r, ab, strict=True))
                if stat > self._gamma_block or forced:
                    self._enter_motion()
                    return Transition("motion", self.n - 1, self.n - 1)
            self._pending.append((mu, var))
            while len(self._pending) > self.cfg.trim_blocks:
                self._commit(*self._pending.popleft())
            return None
        self._acq.append((mu, var, var_line, forced))
        if len(self._acq) < self.cfg.settle_blocks:
            return None
        if self._try_acquire():
            cfg = self.cfg
            onset = self.n - cfg.settle_blocks * cfg.block_len - self._delay
            return Transition("rest", self.n - 1, max(0, onset))
        if self.state == "waiting":
            self.state = "moving"
            return Transition("moving", self.n - 1, self.n - 1)
        return None

    def _floor(self, c: int, r_c: float) -> float:
        """Smallest credible variance of y at rest (trapezoid units): the sensor's own resolution.

        int16 fields: uniform quantisation, LSB^2/12; float32 fields (HIGHRES_IMU): half an ulp
        of the reading; and 16 fixed-point quanta. Without it a noiseless or truncated stream would
        make s^2 = 0 and every last-bit flip "motion".
        """
        q = _QUANTA[c]
        x = abs(r_c) * self._to_si[c]
        var_si = max(self._lsb[c] ** 2 / 12.0, (x * 2.0**-23) ** 2 / 12.0, (16.0 * q) ** 2)
        return var_si / (q * q) * self._w2

    def _try_acquire(self) -> bool:
        cfg, blocks = self.cfg, list(self._acq)
        if any(b[3] for b in blocks):
            return False
        nb = len(blocks)
        r = [sum(b[0][c] for b in blocks) / nb for c in range(6)]
        # noise of y from the scatter about a line in each block: a smooth motion (braking,
        # a turn) does not pass for noise, vibration and white noise do
        within = [max(sum(b[2][c] for b in blocks) / nb / (1.0 - self._kappa_line),
                      self._floor(c, r[c])) for c in range(6)]
        dev2 = [[(b[0][c] - r[c]) ** 2 for c in range(6)] for b in blocks]
        scatter = [sum(d[c] for d in dev2) / nb for c in range(6)]
        # physical bounds: what still counts as rest (module docstring). Motion moves the block
        # means; vibration, even aliased to a few Hz, stays inside the blocks and is not bounded.
        k_g, k_a = self._to_si[0], self._to_si[3]
        if math.sqrt(r[0] ** 2 + r[1] ** 2 + r[2] ** 2) * k_g > cfg.max_rate_rad_s:
            return False
        if math.sqrt(scatter[0] + scatter[1] + scatter[2]) * k_g > cfg.max_rate_jitter_rad_s:
            return False
        if math.sqrt(scatter[3] + scatter[4] + scatter[5]) * k_a > cfg.max_accel_jitter_m_s2:
            return False
        # do the block means agree as well as the within-block noise predicts? chi2, 6(J-1) dof
        q = sum(d[c] / (self._kappa * within[c]) for d in dev2 for c in range(6))
        if q > self._q_settle:
            return False
        self.state = "rest"
        self._anchor = r
        self._floors = [self._floor(c, r[c]) for c in range(6)]
        peak = [max(b[1][c] + d[c] for b, d in zip(blocks, dev2, strict=True)) for c in range(6)]
        self._set_reference(r, [INITIAL_VARIANCE_INFLATION * max(peak[c], within[c])
                                for c in range(6)])
        self._ring.clear()
        self._sums = [[0.0] * 6 for _ in range(3)]
        self._commits = 0
        self._within = within
        prior = self._prior
        same_noise = prior is not None and all(
            w <= PRIOR_NOISE_RATIO * pw for w, pw in zip(within, prior[1], strict=True))
        self._a_block = list(prior[0]) if same_noise else None
        return True

    def _set_reference(self, r: list[float], s2: list[float]) -> None:
        self.r = list(r)
        self.s2 = list(s2)
        self.a = [1.0 / v for v in s2]
        self._r_col = np.array(self.r).reshape(6, 1)
        self._a_col = np.array(self.a).reshape(6, 1)

    @staticmethod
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

    def _floors_of(self, s1: list[float], k: int) -> list[float]:
        return [self._floor(c, self._anchor[c] + s1[c] / k) for c in range(6)]

    def _floor_many(self, r_abs: np.ndarray) -> np.ndarray:
        """:meth:`_floor` for (W, 6) |r| at once, to within a few ulps (screening only)."""
        q = np.array(_QUANTA)
        x = r_abs * np.array(self._to_si)
        lsb2 = np.array(self._lsb) ** 2 / 12.0
        var_si = np.maximum(np.maximum(lsb2, (x * 2.0**-23) ** 2 / 12.0), (16.0 * q) ** 2)
        return var_si / (q * q) * self._w2

    def _commit(self, mu: list[float], var: list[float]) -> None:
        """A rest block older than the edge trim updates the reference r and the noise s^2."""
        dm = [m - a for m, a in zip(mu, self._anchor, strict=True)]
        ring = self._ring
        popped = ring.push(dm, var)
        s1, s2, sv = self._sums
        if popped is not None:
            odm, ovar = popped
            s1 = [x + d - o for x, d, o in zip(s1, dm, odm, strict=True)]
            s2 = [x + d * d - o * o for x, d, o in zip(s2, dm, odm, strict=True)]
            sv = [x + v - o for x, v, o in zip(sv, var, ovar, strict=True)]
        else:
            s1 = [x + d for x, d in zip(s1, dm, strict=True)]
            s2 = [x + d * d for x, d in zip(s2, dm, strict=True)]
            sv = [x + v for x, v in zip(sv, var, strict=True)]
        self._commits += 1
        if self._commits % self.cfg.reference_blocks == 0:  # bound the running-sum round-off
            s1, s2, sv = self._recompute(*ring.ordered())
            self._floors = self._floors_of(s1, len(ring))
        self._sums = [s1, s2, sv]
        k = len(ring)
        if k < MIN_REFERENCE_BLOCKS:
            return
        mean_dm = [x / k for x in s1]
        scatter = [max(q / k - m * m, 0.0) for q, m in zip(s2, mean_dm, strict=True)]
        # mean square of y about r: within-block variance + scatter of the block means
        var_y = [max(v / k + sc, fl) for v, sc, fl in zip(sv, scatter, self._floors, strict=True)]
        self._set_reference([a + m for a, m in zip(self._anchor, mean_dm, strict=True)], var_y)
        if k >= MIN_BLOCK_TEST_BLOCKS:
            inflate = (1.0 + 2.0 * math.sqrt(2.0 / k)) * k / (k - 1)  # unbiased, then margin
            self._a_block = [1.0 / (max(sc, self._kappa * fl) * inflate)
                             for sc, fl in zip(scatter, self._floors, strict=True)]
            self._prior = (self._a_block, self._within)
