"""Lost IMU samples filled for the stationarity detector by autoregressive interpolation.

Engine or rotor vibration is thousands of times a navigation-grade gyro's noise. The detector's
low-pass works on consecutive samples: a lost one shifts the vibration's phase inside its window,
and linear or mean fills miss a 37 Hz swing by most of its amplitude; either looks like motion.
The vibration is predictable, though: each channel is modelled as AR(p) with a constant, fitted by
least squares on the stream just before, and the lost samples are the values that minimise the
model's prediction error over the neighbourhood (Janssen, Veldhuis & Vries, "Adaptive
interpolation of discrete-time signals that can be modeled as autoregressive processes", IEEE
Trans. ASSP 34(2), 1986). Sinusoids and harmonics are then filled to within the noise.

Fills feed only the detector: the segment statistics use the samples that arrived (the pipeline
gets each output row with a flag). A run of more than FILL_MAX_S of lost samples is not filled;
the pipeline then bridges or ends the rest (companion.pipeline._gap).

State (:class:`GapFiller`): the last samples out (real and filled, for the model and as the
context before a gap), the model and how many samples ago it was fitted, and the open cluster
(the samples after a gap, held until AR_ORDER consecutive ones arrived, so that the fill sees
both sides). :meth:`GapFiller.push` is the reference; :meth:`GapFiller.feed` passes gap-free
stretches through at once and gives the same output for any batch split.
"""

from __future__ import annotations

import numpy as np

AR_ORDER = 12  # p: up to 5 sinusoids (engine fundamental and harmonics) plus the constant
FILL_MAX_S = 0.25  # longer runs of lost samples are not filled
CLUSTER_MAX = 128  # samples held at most before a cluster of gaps is filled with what there is
FIT_S = 2.0  # the model is fitted on this much of the stream before the gap
REFIT_S = 1.0  # and fitted again when it is older than this


def fit_ar(x: np.ndarray, order: int = AR_ORDER) -> np.ndarray | None:
    """Per channel, x_k = c_0 + sum_i c_i x_(k-i), i = 1..order, by least squares on (n, ch) x:
    (order + 1, ch) coefficients, constant first; None when x is too short to fit."""
    n, nch = x.shape
    if n < 4 * (order + 1):
        return None
    mean = x.mean(axis=0)
    z = x - mean  # centred: gravity does not swamp the conditioning
    out = np.empty((order + 1, nch))
    design = np.ones((n - order, order + 1))
    for c in range(nch):
        for i in range(1, order + 1):
            design[:, i] = z[order - i:n - i, c]
        coef, *_ = np.linalg.lstsq(design, z[order:, c], rcond=None)
        out[0, c] = coef[0] + mean[c] * (1.0 - coef[1:].sum())  # constant of the raw series
        out[1:, c] = coef[1:]
    return out


def interpolate(x: np.ndarray, missing: np.ndarray, coef: np.ndarray) -> np.ndarray:
    """x (n, ch) with the rows ``missing`` (bool (n,)) unknown: those rows set to the values that
    minimise sum_k e_k^2, e_k = x_k - c_0 - sum_i c_i x_(k-i), over k = p .. n-1 (Janssen et al.
    1986, eq. 6). There must be more residuals than unknowns."""
    n, nch = x.shape
    p = coef.shape[0] - 1
    idx = np.flatnonzero(missing)
    out = x.copy()
    if not idx.size:
        return out
    known = ~missing
    rows = np.arange(p, n)
    for c in range(nch):
        a = np.zeros((n - p, n))  # e = A x - c_0: row k has 1 at k and -c_i at k - i
        a[rows - p, rows] = 1.0
        for i in range(1, p + 1):
            a[rows - p, rows - i] = -coef[i, c]
        rhs = a[:, known] @ x[known, c] - coef[0, c]
        sol, *_ = np.linalg.lstsq(a[:, idx], -rhs, rcond=None)
        out[idx, c] = sol
    return out


class GapFiller:
    """One run's samples in, the same samples plus fills for the lost ones out, in time order.

    Output rows: (t_s, x (6,), real). ``period_s`` is the run's measured sample period.
    """

    def __init__(self, period_s: float, order: int = AR_ORDER) -> None:
        self.period_s = period_s
        self.order = order
        self.fill_max = max(1, round(FILL_MAX_S / period_s))
        self.history_len = max(8 * (order + 1), round(FIT_S / period_s))
        self.refit_after = max(order + 1, round(REFIT_S / period_s))
        self._ring = np.empty((self.history_len, 6))  # the newest samples out (real and filled)
        self._ring_pos = 0  # where the next one goes
        self._ring_size = 0
        self._kept: list[list[float]] = []  # rows of keep_row() not yet in the ring
        self.coef: np.ndarray | None = None
        self.coef_age = 0  # samples out since the model was fitted
        self.t_last: float | None = None  # newest sample in
        self.pending_t: list[float] = []  # the open cluster: times, values (NaN: lost), ...
        self.pending_x: list[np.ndarray] = []
        self.pending_real: list[bool] = []
        self.real_run = 0  # consecutive real samples at the end of the open cluster
        self.filled = 0  # samples filled
        self.unfilled_gaps = 0  # runs of lost samples longer than fill_max

    def resume(self) -> None:
        """The stream went on after a gap that was not filled: the next samples start afresh
        (the model is kept: the vibration has not changed; the context before a gap has)."""
        self._refit(self.history)  # from the stream before the gap, while it is at hand
        self.t_last = None
        self._ring_pos = self._ring_size = 0  # while not full, the ring holds rows 0 .. size - 1

    @property
    def history(self) -> np.ndarray:
        """The newest samples out, oldest first (a copy)."""
        self._write_kept()
        k, pos = self._ring_size, self._ring_pos
        if k < self.history_len:
            return self._ring[pos - k:pos].copy()
        return np.concatenate([self._ring[pos:], self._ring[:pos]])

    def keep_row(self, x: list[float]) -> None:
        """One real sample out that needed no filling (the live path's usual case); written to
        the history in bulk (a numpy row assignment per sample costs more than the rest)."""
        kept = self._kept
        kept.append(x)
        if len(kept) >= 64:
            self._write_kept()

    def _write_kept(self) -> None:
        if self._kept:
            rows, self._kept = np.array(self._kept), []
            self._remember(rows)

    # ------------------------------------------------------------------ the reference

    def missing_before(self, t_s: float) -> int:
        """Samples lost between the newest sample in and one at t_s."""
        if self.t_last is None:
            return 0
        return max(0, round((t_s - self.t_last) / self.period_s) - 1)

    def push(self, t_s: float, x: np.ndarray) -> tuple[list, int | None]:
        """One sample; returns (rows out, None) or, when it follows a gap too long to fill,
        (rows out, k) with k lost samples (-1: the clock went back): the sample was not taken;
        the caller bridges or breaks, calls :meth:`resume` and pushes it again."""
        out: list = []
        if self.t_last is not None and t_s <= self.t_last:  # not for a filler: the clock went back
            self._close(out)
            return out, -1
        k = self.missing_before(t_s)
        if k > self.fill_max:
            self.unfilled_gaps += 1
            self._close(out)
            return out, k
        x = np.asarray(x, dtype=np.float64)
        if k:
            gap_t = self.t_last + (t_s - self.t_last) * np.arange(1, k + 1) / (k + 1)
            self.pending_t.extend(gap_t.tolist())
            self.pending_x.extend([np.full(6, np.nan)] * k)
            self.pending_real.extend([False] * k)
            self.real_run = 0
        self.t_last = t_s
        if not self.pending_t:
            self._emit(out, [t_s], x[None], [True])
            return out, None
        self.pending_t.append(t_s)
        self.pending_x.append(x)
        self.pending_real.append(True)
        self.real_run += 1
        if self.real_run >= self.order or len(self.pending_t) >= CLUSTER_MAX:
            self._close(out)
        return out, None

    def flush(self) -> list:
        """End of the stream: fill what is held with what there is."""
        out: list = []
        self._close(out)
        return out

    def _close(self, out: list) -> None:
        if not self.pending_t:
            return
        xs = np.array(self.pending_x)
        real = np.array(self.pending_real)
        history = self.history
        ctx = history[-self.order:]
        self._refit(history)
        lost = int(np.count_nonzero(~real))
        # at least as many residuals e_k (k >= p) as unknowns; the context may be short just
        # after an unfilled gap: later residuals then constrain the first fills backwards
        if self.coef is not None and ctx.shape[0] + xs.shape[0] - self.order >= lost:
            window = np.concatenate([ctx, xs])
            miss = np.concatenate([np.zeros(ctx.shape[0], bool), ~real])
            xs = interpolate(np.where(miss[:, None], 0.0, window), miss, self.coef)[ctx.shape[0]:]
        else:  # no model yet: straight lines between the neighbours (the run's first seconds)
            xs = self._linear(np.array(self.pending_t), xs, real, ctx)
        self.filled += int(np.count_nonzero(~real))
        t = self.pending_t
        self.pending_t, self.pending_x, self.pending_real, self.real_run = [], [], [], 0
        self._emit(out, t, xs, real.tolist())

    def _refit(self, history: np.ndarray) -> None:
        """A model when there is none or it is older than REFIT_S (kept when history is short)."""
        if self.coef is None or self.coef_age >= self.refit_after:
            coef = fit_ar(history, self.order)
            if coef is not None:
                self.coef, self.coef_age = coef, 0

    def _linear(self, t: np.ndarray, xs: np.ndarray, real: np.ndarray, ctx: np.ndarray) -> np.ndarray:
        tk, xk = t[real], xs[real]
        if ctx.shape[0] and self.t_last is not None:  # the last sample before the cluster
            tk = np.concatenate([[t[0] - self.period_s], tk])
            xk = np.concatenate([ctx[-1:], xk])
        out = xs.copy()
        for c in range(6):
            out[~real, c] = np.interp(t[~real], tk, xk[:, c])
        return out

    def _emit(self, out: list, t, xs: np.ndarray, real) -> None:
        out.extend(zip(t, xs, real, strict=True))
        self._remember(xs)

    def _remember(self, xs: np.ndarray) -> None:
        if self._kept:
            self._write_kept()
        cap, k = self.history_len, xs.shape[0]
        self.coef_age += k
        if k >= cap:
            self._ring[:] = xs[-cap:]
            self._ring_pos, self._ring_size = 0, cap
            return
        pos = self._ring_pos
        head = min(k, cap - pos)
        self._ring[pos:pos + head] = xs[:head]
        self._ring[:k - head] = xs[head:]
        self._ring_pos = (pos + k) % cap
        self._ring_size = min(self._ring_size + k, cap)

    # ------------------------------------------------------------------ the vectorised path

    def feed(self, t_s: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, int,
                                                            int | None]:
        """Samples (n,) and (n, 6): (t, x, real) out, the number of samples taken, and the lost
        count of an unfilled gap before sample ``taken`` (None when all were taken)."""
        n = t_s.shape[0]
        parts_t: list[np.ndarray] = []
        parts_x: list[np.ndarray] = []
        parts_r: list[np.ndarray] = []
        i = 0
        while i < n:
            if not self.pending_t and self.t_last is not None:
                prev = np.empty(n - i)
                prev[0] = self.t_last
                prev[1:] = t_s[i:n - 1]
                dt = t_s[i:] - prev
                lost = (dt <= 0.0) | (np.rint(dt / self.period_s) > 1.5)
                j = i + (int(np.argmax(lost)) if lost.any() else n - i)
                if j > i:
                    parts_t.append(t_s[i:j])
                    parts_x.append(x[i:j])
                    parts_r.append(np.ones(j - i, bool))
                    self._remember(x[i:j])
                    self.t_last = float(t_s[j - 1])
                    i = j
                    continue
            rows, gap = self.push(float(t_s[i]), x[i])
            if rows:
                parts_t.append(np.array([r[0] for r in rows]))
                parts_x.append(np.array([r[1] for r in rows]))
                parts_r.append(np.array([r[2] for r in rows], dtype=bool))
            if gap is not None:
                return (*_join(parts_t, parts_x, parts_r), i, gap)
            i += 1
        return (*_join(parts_t, parts_x, parts_r), n, None)


def _join(parts_t, parts_x, parts_r) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    if not parts_t:
        return np.empty(0), np.empty((0, 6)), np.empty(0, bool)
    if len(parts_t) == 1:
        return parts_t[0], parts_x[0], parts_r[0]
    return np.concatenate(parts_t), np.concatenate(parts_x), np.concatenate(parts_r)
