"""What the gap filler's fills add to the gyro's integral between two rests (the turn that a
multi-position alignment joins them by, companion.nav.multiposition): a running ledger of the runs
of fills and of the signal's roughness, read at each rest's reference sample.

The bound is companion.nav.strapdown.fill_variance's, streamed with its own pieces (roughness_sums,
lost_runs): a fill's
error e_k enters the rectangle-rule integral as dt e_k; its variance is taken as that of linear
interpolation from its neighbours, d_k = x_k - (x_(k-1) + x_(k+1)) / 2, measured on the real
samples whose neighbours arrived too; a run of m fills may share its error, var <= m^2 var
(Cauchy-Schwarz); the runs are independent; the largest axis serves all three. Between two marks
the variance is (the runs' sum of m^2) period^2 max_axis(mean d^2), the roughness averaged over the
samples between the marks. A run still open at a mark counts as closed there, and again in full
at the next: the run across a mark is counted at least once, more than once only in the bound's
favour. tests/test_fills.py checks the ledger, fed in any pieces, against fill_variance.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from companion.nav.strapdown import lost_runs, roughness_sums


class FillMark(NamedTuple):
    """The ledger's totals at one sample: the fills' runs (sum of m^2) and the roughness sums."""

    runs_sq: float
    rough_sum: np.ndarray  # (3,) sum of d^2 per axis
    rough_count: int


def variance_between(a: FillMark, b: FillMark, period_s: float) -> float:
    """Variance per axis (rad^2 for a gyro) that the fills between marks a and b add to the
    integral; inf when fills were there but too few real samples in a row to say what they missed."""
    runs_sq = b.runs_sq - a.runs_sq
    if runs_sq <= 0.0:
        return 0.0
    count = b.rough_count - a.rough_count
    if count < 3:
        return math.inf
    return runs_sq * period_s**2 * float(np.max((b.rough_sum - a.rough_sum) / count))


class FillLedger:
    """Fed every sample the integrator is fed (real or a fill), in order; ``resume`` at a gap that
    was not filled (nothing is integrated across it)."""

    def __init__(self) -> None:
        self.runs_sq = 0.0  # sum of m^2 over the closed runs of fills
        self._open = 0  # the run of fills still going
        self.rough_sum = np.zeros(3)
        self.rough_count = 0
        self._last: list[tuple[tuple[float, float, float], bool]] = []  # up to two samples before

    def resume(self) -> None:
        self.runs_sq += float(self._open) ** 2
        self._open = 0
        self._last = []

    def push(self, w0: float, w1: float, w2: float, real: bool) -> None:
        """One sample (the reference for feed)."""
        if real:
            self.runs_sq += float(self._open) ** 2
            self._open = 0
        else:
            self._open += 1
        if len(self._last) == 2:
            (x0, r0), (x1, r1) = self._last
            if r0 and r1 and real:
                for k, xk in enumerate((w0, w1, w2)):
                    d = x1[k] - 0.5 * (x0[k] + xk)
                    self.rough_sum[k] += d * d
                self.rough_count += 1
            self._last = [self._last[1], ((w0, w1, w2), real)]
        else:
            self._last.append(((w0, w1, w2), real))

    def feed(self, omega_b_rad_s: np.ndarray, real: np.ndarray | None) -> None:
        """Samples (n, 3) and which arrived ((n,) bool; None: all): push() for each."""
        w = np.asarray(omega_b_rad_s, dtype=float)
        n = w.shape[0]
        if n == 0:
            return
        ok = np.ones(n, dtype=bool) if real is None else np.asarray(real, dtype=bool)
        # roughness on the trios, the two samples carried from before included
        xs = np.concatenate([np.array([x for x, _ in self._last], dtype=float).reshape(-1, 3), w])
        rs = np.concatenate([np.array([r for _, r in self._last], dtype=bool), ok])
        sums, count = roughness_sums(xs, rs)
        self.rough_sum += sums
        self.rough_count += count
        self._last = [(tuple(float(v) for v in xs[i]), bool(rs[i])) for i in range(max(0, xs.shape[0] - 2),
                                                                                    xs.shape[0])]
        # runs of fills, the open one continued
        lost = ~ok
        if not lost.any():
            self.runs_sq += float(self._open) ** 2
            self._open = 0
            return
        runs = lost_runs(lost).astype(float)
        if lost[0]:
            runs[0] += self._open
        else:
            self.runs_sq += float(self._open) ** 2
        if lost[-1]:
            self._open = int(runs[-1])
            runs = runs[:-1]
        else:
            self._open = 0
        self.runs_sq += float(np.sum(runs * runs))

    def mark(self) -> FillMark:
        return FillMark(self.runs_sq + float(self._open) ** 2, self.rough_sum.copy(), self.rough_count)
