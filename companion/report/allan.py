"""Overlapping Allan deviation of gyro rates at rest, and a bounded buffer of one rest's samples.

Overlapping ADEV after IEEE Std 952-1997 (annex C) and Riley, NIST SP 1065 (eq. 10), from the phase
(integrated rate) with cumulative sums; octave-spaced tau. Pure numpy.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np


class AllanDeviation(NamedTuple):
    tau_s: np.ndarray  # (K,) averaging times, s
    adev: np.ndarray  # (K, 3) per axis, in the input's unit (rad/s for gyro rates)
    samples: int  # raw samples the rest held
    t_start_s: float  # IMU time of the first and last sample used
    t_end_s: float


def overlapping_adev(rate: np.ndarray, tau0_s: float, *, max_fraction: float = 0.25
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Overlapping Allan deviation of rate samples (n,) or (n, k) taken every tau0_s seconds.

    Phase x_0 = 0, x_i = tau0 * sum(rate[:i]); for m = 1, 2, 4, ... (m <= max_fraction * n):
    sigma^2(m tau0) = sum_i (x_{i+2m} - 2 x_{i+m} + x_i)^2 / (2 (m tau0)^2 (N - 2m)), N = n + 1
    (NIST SP 1065 eq. 10). White rate noise of density N_w gives N_w / sqrt(tau).
    Returns (tau_s (K,), adev (K,) or (K, k)); both empty when n < 4.
    """
    y = np.asarray(rate, dtype=np.float64)
    if not (math.isfinite(tau0_s) and tau0_s > 0):
        raise ValueError(f"tau0_s must be finite and > 0, got {tau0_s!r}")
    squeeze = y.ndim == 1
    y2 = y.reshape(y.shape[0], -1)
    n = y2.shape[0]
    # the mean is removed first: it does not change the ADEV but keeps the phase small (precision)
    x = np.zeros((n + 1, y2.shape[1]))
    if n:
        np.cumsum((y2 - y2.mean(axis=0)) * tau0_s, axis=0, out=x[1:])
    m_max = int(max_fraction * n)
    ms = [1 << j for j in range(64) if (1 << j) <= m_max]
    taus = np.array([m * tau0_s for m in ms], dtype=np.float64)
    out = np.empty((len(ms), y2.shape[1]))
    big_n = n + 1
    for k, m in enumerate(ms):
        d = x[2 * m:] - 2.0 * x[m:big_n - m] + x[:big_n - 2 * m]
        out[k] = np.sqrt(np.einsum("ij,ij->j", d, d) / (2.0 * (m * tau0_s) ** 2 * (big_n - 2 * m)))
    return taus, (out[:, 0] if squeeze else out)


class RestBuffer:
    """One rest's gyro samples, in at most ``max_rows`` rows: when full, pairs of rows are averaged
    (the block length doubles), so memory stays bounded (3 MB at the default) for any rest length.

    The ADEV is then computed from block means, for tau >= one block: still the overlapping
    estimator, at a stride of one block (a little less averaging at short tau, no bias).
    """

    def __init__(self, t_open_s: float, max_rows: int = 1 << 17) -> None:
        self.t_open_s = t_open_s  # samples before this IMU time are not part of the rest
        self.max_rows = max(16, max_rows & ~1)
        self.block = 1  # raw samples per row
        self.t = np.empty(self.max_rows)  # time of each row's first sample
        self.w = np.empty((self.max_rows, 3), dtype=np.float32)  # row means, rad/s
        self.rows = 0
        self.samples = 0
        self.last_t_s = -math.inf
        self._pending_t: np.ndarray | None = None  # < block raw samples not yet in a row
        self._pending_w: np.ndarray | None = None

    def add(self, t_s: np.ndarray, omega: np.ndarray) -> None:
        """Samples (increasing time) after the ones already added; earlier ones are ignored."""
        lo = int(np.searchsorted(t_s, max(self.t_open_s, self.last_t_s), side="left"))
        if lo < t_s.shape[0] and t_s[lo] == self.last_t_s:
            lo += 1
        t, w = t_s[lo:], omega[lo:]
        if not t.shape[0]:
            return
        self.last_t_s = float(t[-1])
        self.samples += t.shape[0]
        if self._pending_t is not None:
            t = np.concatenate([self._pending_t, t])
            w = np.concatenate([self._pending_w, w])
            self._pending_t = self._pending_w = None
        while True:
            whole = (t.shape[0] // self.block) * self.block
            nrows = whole // self.block
            if self.rows + nrows <= self.max_rows:
                break
            self._halve()
        if whole < t.shape[0]:
            self._pending_t, self._pending_w = t[whole:].copy(), np.array(w[whole:])
        if nrows:
            b = self.block
            self.t[self.rows:self.rows + nrows] = t[:whole:b]
            self.w[self.rows:self.rows + nrows] = w[:whole].reshape(nrows, b, 3).mean(axis=1)
            self.rows += nrows

    def _halve(self) -> None:
        k = self.rows // 2
        odd = self.rows % 2
        self.t[:k] = self.t[:2 * k:2]
        self.w[:k] = 0.5 * (self.w[0:2 * k:2] + self.w[1:2 * k:2])
        if odd:  # the unpaired last row goes back to pending: its block of samples, each its mean
            # (exact: a row keeps only the mean, and the new row's mean is the same either way)
            rep_t = np.full(self.block, self.t[self.rows - 1])
            rep_w = np.repeat(self.w[self.rows - 1:self.rows].astype(np.float64), self.block, axis=0)
            self._pending_t = rep_t if self._pending_t is None else np.concatenate([rep_t, self._pending_t])
            self._pending_w = rep_w if self._pending_w is None else np.concatenate([rep_w, self._pending_w])
        self.rows = k
        self.block *= 2

    def allan(self, t_start_s: float, t_end_s: float) -> AllanDeviation | None:
        """ADEV of the rows whose samples lie within [t_start_s, t_end_s] (the rest's used span)."""
        t = self.t[:self.rows]
        lo = int(np.searchsorted(t, t_start_s, side="left"))
        hi = int(np.searchsorted(t, t_end_s, side="right")) - 1  # the last row starts before the end
        if hi - lo < 8:
            return None
        tt = t[lo:hi]
        tau0 = float(np.median(np.diff(tt))) if tt.shape[0] > 1 else math.nan
        if not (math.isfinite(tau0) and tau0 > 0):
            return None
        taus, adev = overlapping_adev(self.w[lo:hi], tau0)
        return AllanDeviation(taus, adev, (hi - lo) * self.block, float(tt[0]), float(tt[-1]) + tau0)
