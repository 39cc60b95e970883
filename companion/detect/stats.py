"""Exact arithmetic of the stationarity detector (companion.detect.stationarity): fixed-point quanta, the
chi-square tails, the quantiser and the block moments, each in a per-block and a many-block form.

Nothing here keeps state. The many-block forms give the per-block results bit for bit (the same
integer sums, then correctly rounded quotients); see companion.detect.stationarity for the algorithm.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from companion._kernels import Kernel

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
INT16_SATURATION_LSB = 32766.5  # |x| >= 32767 LSB: the int16 field is clipped (docs/autopilots.md)
_QUANTA = (GYRO_QUANTUM_RAD_S,) * 3 + (ACCEL_QUANTUM_M_S2,) * 3
_EXACT_LIMIT = 2**52  # |y| below this: the vectorised block moments are exact (_round_div)
_POW2 = np.left_shift(1, np.arange(63, dtype=np.int64))  # 2^0 .. 2^62, for bit lengths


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


def trapezoid_run(v: np.ndarray, hist: np.ndarray, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The trapezoid low-pass (companion.detect.parts.LowPass) over a (6, n) int64 batch v, from
    hist (6, 2M) int64, the last 2M inputs oldest first, and state (12,) int64, the running sums
    S then T: returns T (6, n) and the new state. s_k = S + sum (x_(k+2M) - 2 x_(k+M) + x_k)
    over x = [hist | v], t_k = T + sum s (two boxcars of M, cascaded, as running sums). The
    compiled kernel when it is on, else :func:`_trapezoid_numpy`; exact integers either way."""
    if KERNEL.on:
        t = np.empty((6, v.shape[1]), np.int64)
        return t, np.frombuffer(KERNEL.module.trapezoid(v, hist, state, t), np.int64)
    return _trapezoid_numpy(v, hist, state)


def _trapezoid_numpy(v: np.ndarray, hist: np.ndarray,
                     state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`trapezoid_run` in numpy: the reference of the compiled kernel's trapezoid."""
    m, n = hist.shape[1] // 2, v.shape[1]
    if n == 0:
        return np.empty((6, 0), dtype=np.int64), np.array(state, dtype=np.int64)
    x = np.concatenate([hist, v], axis=1)
    s = x[:, 2 * m:] - x[:, m:m + n]  # exact integers: the order of the terms is free
    s -= x[:, m:m + n]
    s += x[:, :n]
    np.cumsum(s, axis=1, out=s)
    s += state[:6, None]
    t = np.cumsum(s, axis=1)
    t += state[6:, None]
    return t, np.concatenate([s[:, -1], t[:, -1]])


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


def _block_sums_numpy(y_blocks: np.ndarray, line: bool) -> tuple | None:
    """The integer part of :func:`_moments_many`: (y0, y_min, y_max, shift, s1, s2, sk), each
    (6, K) int64, sk None unless ``line``; None when some |y| >= 2^52. The reference of the
    compiled companion/detect/_kernel.c (tests/test_detect_kernel.py holds the two equal)."""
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
    sk = z @ np.arange(b, dtype=np.int64) if line else None
    return y0, y_min, y_max, sh, s1, s2, sk


def _block_sums_kernel(y_blocks: np.ndarray, line: bool) -> tuple | None:
    """_block_sums_numpy in C: two passes over each block, no temporaries."""
    got = KERNEL.module.block_sums(y_blocks, line)
    if got is None:
        return None
    shape = y_blocks.shape[:2]
    y0, y_min, y_max, sh, s1, s2, sk = (np.frombuffer(a, np.int64).reshape(shape) for a in got)
    return y0, y_min, y_max, sh, s1, s2, sk if line else None


KERNEL = Kernel("companion.detect._kernel", ("block_sums", "trapezoid"))


def _moments_many(y_blocks: np.ndarray, line: bool) -> _ManyMoments | None:
    """:func:`block_moments_many`, plus each block's y range; the line fit only if ``line``."""
    b = y_blocks.shape[2]
    sums = (_block_sums_kernel if KERNEL.on else _block_sums_numpy)(y_blocks, line)
    if sums is None:
        return None
    y0, y_min, y_max, sh, s1, s2, sk = sums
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
