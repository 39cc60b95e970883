"""Lost IMU samples filled by autoregressive interpolation, so that the stationarity detector and
the segment means see a uniform stream.

Engine or rotor vibration is thousands of times a navigation-grade gyro's noise. The detector's
low-pass works on consecutive samples: a lost one shifts the vibration's phase inside its window,
and linear or mean fills miss a 37 Hz swing by most of its amplitude; either looks like motion.
The vibration is predictable, though: each channel is modelled as AR(p) with a constant, fitted by
least squares on the stream just before, and the lost samples are the values that minimise the
model's prediction error over the neighbourhood (Janssen, Veldhuis & Vries, "Adaptive
interpolation of discrete-time signals that can be modeled as autoregressive processes", IEEE
Trans. ASSP 34(2), 1986). Sinusoids and harmonics are then filled to within the noise.

The fills feed the detector and the segment means (a mean of vibration samples with one missing
does not vanish) but are not counted as samples: each output row carries a flag, and each fill
the 1-sigma of its error (:meth:`GapFiller.take_fill_sd`), which the detector's tests and the
outage test add to their variances. A run of more
than FILL_MAX_S of lost samples, or one without AR_ORDER samples of context before it, is not
filled: the pipeline then bridges it or ends the rest (companion.pipeline._gap). Until a first
model exists, lost samples get straight lines.

State (:class:`GapFiller`): the last samples out (real and filled, for the model and as the
context before a gap), the model and how many samples ago it was fitted, and the open cluster
(the samples after a gap, held until as many consecutive ones arrived as were lost, at least
AR_ORDER and at most LEVEL_MAX, so that the fill sees both sides and its level is known from as
many samples as it replaces; once CLUSTER_MAX are held, those up to its last run of AR_ORDER
real ones go out). :meth:`GapFiller.push` is the reference; :meth:`GapFiller.feed` passes gap-free
stretches through at once and gives the same output for any batch split.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from companion.nav.strapdown import lost_runs

AR_ORDER = 12  # p: up to 5 sinusoids (engine fundamental and harmonics) plus the constant
FILL_MAX_S = 0.25  # longer runs of lost samples are not filled
# Samples held at most before a cluster of gaps is filled: up to the end of its last run of
# AR_ORDER real samples after a lost one (the rest stays held, a cluster of its own), with what
# there is when it has none. Filled as a whole with the one real sample after its last run (5 %
# bursty loss under 37-43 Hz tones: 29 lost after 105 held), fills stood up to 5e-3 rad/s off,
# their honest sd large, and the segment mean took them as the stream: the heading of a 150 s
# rest 2.0 of the intact fix's sigmas off, its sigma 2.5 times the intact one's. (Holding such a
# cluster until AR_ORDER more arrived instead made clusters of 1.5 s at 100 Hz whose fills saw a
# start of motion: a rest split before its end.)
CLUSTER_MAX = 128
# The model is fitted on FIT_S of the stream before the gap, and again when older than REFIT_S.
# At 2 s and 1 s, the first fills of a rest came from a model fitted on the braking before it:
# errors of 4 times a navigation gyro's noise in the first used second (1.3 with these), and a
# heading 1.0 of its sigma off at the first fix of a 5 % lossy rest (0.8 with these). The shorter
# fit costs 1.5 % of fill accuracy in a steady vibration and tracks a wandering one better.
FIT_S = 1.0
REFIT_S = 0.25
# A run of k lost samples is filled with k real ones (up to LEVEL_MAX) on each side of it: the
# level of the fills (the model's constant, solved with them) is then known from as many samples
# as were lost. With AR_ORDER on each side only, 48 fills of a quiet gyro shared one level error
# of about a sample's noise: the low-passed stream stood 4 of its sigmas off and the detector saw
# motion (a 5 % bursty loss split a quiet rest), and in the means 48 fills counted as one sample
# repeated 48 times.
LEVEL_MAX = 64
KEPT_ROWS = 64  # live rows gathered before they go into the history at once


def fit_ar(x: np.ndarray, order: int = AR_ORDER, *, with_var: bool = False):
    """Per channel, x_k = c_0 + sum_i c_i x_(k-i), i = 1..order, by least squares on (n, ch) x:
    (order + 1, ch) coefficients, constant first; None when x is too short to fit. All channels
    at once, through their normal equations (centred first: gravity does not swamp them); rows
    of NaN mark cuts in the stream, and no equation spans one.

    with_var: (coef, residual variance (ch,)) instead, the variance of the one-step prediction
    error e_k with its degrees of freedom (equations less coefficients): what the fills'
    uncertainty is built from (:func:`interpolate`)."""
    n, nch = x.shape
    known = np.isfinite(x).all(axis=1)  # a NaN row marks where the stream was cut
    if n <= order or np.count_nonzero(known) < 4 * (order + 1):
        return None
    with np.errstate(all="ignore"):
        mean = x[known].mean(axis=0)
        z = x - mean
    design = np.empty((n - order, order + 1, nch))  # [1, z_(k-1), .., z_(k-order)] per channel
    design[:, 0] = 1.0
    for i in range(1, order + 1):
        design[:, i] = z[order - i:n - i]
    rows = np.isfinite(design).all(axis=(1, 2)) & known[order:]  # windows across a cut: left out
    if np.count_nonzero(rows) < 4 * (order + 1):
        return None
    design = np.ascontiguousarray(design[rows].transpose(2, 0, 1))  # (ch, k, order + 1)
    target = z[order:][rows].T[:, :, None]  # (ch, k, 1)
    with np.errstate(all="ignore"):  # readings beyond any sensor's range make it non-finite
        gram = design.transpose(0, 2, 1) @ design  # batched BLAS (einsum's loop: 20x slower)
        rhs = (design.transpose(0, 2, 1) @ target)[:, :, 0]
        try:
            coef = np.linalg.solve(gram, rhs[:, :, None])[:, :, 0].T  # (order + 1, ch)
        except (np.linalg.LinAlgError, ValueError):
            return None
        coef[0] += mean * (1.0 - coef[1:].sum(axis=0))  # the constant of the raw series
        if not np.isfinite(coef).all():
            return None
        if not with_var:
            return coef
        centred = coef.copy()
        centred[0] -= mean * (1.0 - coef[1:].sum(axis=0))
        resid = target[:, :, 0] - np.einsum("ckj,jc->ck", design, centred)
        dof = max(1, design.shape[1] - (order + 1))
        var = (resid * resid).sum(axis=1) / dof
    return (coef, var) if np.isfinite(var).all() else None


def interpolate(x: np.ndarray, missing: np.ndarray, coef: np.ndarray, *,
                local_level: bool = False, resid_var: np.ndarray | None = None):
    """x (n, ch) with the rows ``missing`` (bool (n,)) unknown: those rows set to the values that
    minimise sum_k e_k^2, e_k = x_k - c_0 - sum_i c_i x_(k-i), over k = p .. n-1 (Janssen et al.
    1986, eq. 6), all channels at once through the normal equations. There must be at least as
    many residuals as unknowns (one more with local_level).

    local_level: c_0 is an unknown too, solved with the missing rows, instead of the fitted
    one. The fitted constant holds the level of the stream the model was fitted on, up to
    FIT_S before: right after a turn or a braking (a level that still settles) it pulled the
    fills towards that old level, by 6e-3 rad/s on a gyro at rest, 80x the Earth rate. The level
    of the window itself is what the fills must follow; exact data stay exactly filled.

    resid_var: the model's one-step prediction-error variance per channel (fit_ar with_var):
    then (filled x, sd (n, ch)) with sd the 1-sigma of each fill's error, 0 on the known rows.
    The fills are the least-squares (for a Gaussian AR process, the conditional-mean) solution of
    a linear model with residuals of that variance, so their error covariance is
    resid_var (D^T D)^-1 over the unknowns (the local level included), D the design above
    (Janssen et al. 1986, sec. III; any linear least-squares problem, e.g. Bjorck, Numerical
    Methods for Least Squares Problems, 1.1.4). A gap closed with few samples after it (the next
    gap came too soon) has a poorly determined level: its fills get the large sd they deserve."""
    n, nch = x.shape
    p = coef.shape[0] - 1
    idx = np.flatnonzero(missing)
    out = x.copy()
    if not idx.size:
        return out
    a = -coef.copy()  # e_k = sum_i a_i x_(k-i) + a_0 ... with a_0 = 1 on x_k, and the constant
    a[0] = 1.0
    x0 = np.where(missing[:, None], 0.0, x)
    r = sum(a[i] * x0[p - i:n - i] for i in range(p + 1))  # residuals, unknowns at 0
    if not local_level:
        r = r - coef[0]
    lag = np.arange(p, n)[:, None] - idx[None, :]  # (n - p, L): which a_i multiplies unknown j
    inside = (lag >= 0) & (lag <= p)
    design = np.where(inside[:, :, None], a[np.clip(lag, 0, p)], 0.0).transpose(2, 0, 1)  # (ch, k, L)
    if local_level:  # d e_k / d c_0 = -1: one more unknown per channel
        design = np.concatenate([design, np.full((nch, n - p, 1), -1.0)], axis=2)
    gram = design.transpose(0, 2, 1) @ design
    rhs = design.transpose(0, 2, 1) @ r.T[:, :, None]
    try:
        sol = np.linalg.solve(gram, -rhs)[:, :, 0]
    except np.linalg.LinAlgError:
        sol = np.stack([np.linalg.lstsq(design[c], -r[:, c], rcond=None)[0] for c in range(nch)])
    out[idx] = sol[:, :idx.size].T
    if resid_var is None:
        return out
    sd = np.zeros_like(out)
    with np.errstate(all="ignore"):
        try:
            diag = np.diagonal(np.linalg.inv(gram), axis1=1, axis2=2)[:, :idx.size]  # (ch, L)
        except np.linalg.LinAlgError:
            diag = np.full((nch, idx.size), np.inf)
        sd[idx] = np.sqrt(np.maximum(diag, 0.0) * np.asarray(resid_var)[:, None]).T
    return out, sd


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
        self._ring_real = np.ones(self.history_len, dtype=bool)  # which of them arrived
        self._ring_pos = 0  # where the next one goes
        self._ring_size = 0
        # rows out that needed no filling, not yet in the ring: take_clean() appends them one by
        # one (fewer than KEPT_ROWS), they go into the ring in bulk when it is read or written
        self.kept: list[list[float]] = []
        self.context = 0  # samples out since the run began or the last cut (unfilled gap)
        self.coef: np.ndarray | None = None
        self.resid_var: np.ndarray | None = None  # the model's one-step prediction-error variance
        self.coef_age = 0  # samples out since the model was fitted
        self.t_last: float | None = None  # newest sample in
        self.pending_t: list[float] = []  # the open cluster: times, values (NaN: lost), ...
        self.pending_x: list[np.ndarray] = []
        self.pending_real: list[bool] = []
        self.real_run = 0  # consecutive real samples at the end of the open cluster
        self.need_after = order  # real samples after the newest lost run before the cluster closes
        self.pending_linear = False  # the open cluster began before there was a model
        self.filled = 0  # samples filled
        # the 1-sigma (6,) of each fill's error, in the order the fills went out, until the
        # caller takes them (take_fill_sd): what the detector must not count as data
        self.fill_sd: deque[np.ndarray] = deque()
        self.unfilled_gaps = 0  # runs of lost samples longer than fill_max

    def resume(self) -> None:
        """The stream went on after a gap that was not filled: the next gap needs AR_ORDER new
        samples of context before it (the history before the cut still serves the model)."""
        self.t_last = None
        self._remember(np.full((1, 6), np.nan))  # the cut: no model equation may span it
        self.context = 0

    @property
    def history(self) -> np.ndarray:
        """The newest samples out, oldest first (a copy)."""
        return self._ordered(self._ring)

    @property
    def history_real(self) -> np.ndarray:
        """Which rows of :attr:`history` arrived (False: fills), oldest first (a copy)."""
        return self._ordered(self._ring_real)

    def _ordered(self, ring: np.ndarray) -> np.ndarray:
        self._write_kept()
        k, pos = self._ring_size, self._ring_pos
        if k < self.history_len:
            return ring[pos - k:pos].copy()
        return np.concatenate([ring[pos:], ring[:pos]])

    def _write_kept(self) -> None:
        if self.kept:
            rows, self.kept = np.array(self.kept), []
            self._remember(rows)

    # ------------------------------------------------------------------ the reference

    def missing_before(self, t_s: float) -> int:
        """Samples lost between the newest sample in and one at t_s."""
        if self.t_last is None:
            return 0
        return max(0, round((t_s - self.t_last) / self.period_s) - 1)

    def push(self, t_s: float, x: np.ndarray) -> tuple[list, int | None]:
        """One sample; returns (rows out, None) or, when it follows a gap that is not filled
        (longer than FILL_MAX_S, or without AR_ORDER samples of context before it and a model:
        the first samples of a run or after an unfilled gap), (rows out, k) with k lost samples
        (-1: the clock went back): the sample was not taken; the caller bridges or breaks,
        calls :meth:`resume` and pushes it again."""
        out: list = []
        if self.t_last is not None and t_s <= self.t_last:  # not for a filler: the clock went back
            self._close(out)
            return out, -1
        k = self.missing_before(t_s)
        if k and not (k <= self.fill_max and (self.pending_t or self._can_fill())):
            self.unfilled_gaps += 1
            self._close(out)
            return out, k
        if k and not self.pending_t:
            self.pending_linear = self.coef is None
        x = np.asarray(x, dtype=np.float64)
        if k:
            gap_t = self.t_last + (t_s - self.t_last) * np.arange(1, k + 1) / (k + 1)
            self.pending_t.extend(gap_t.tolist())
            self.pending_x.extend([np.full(6, np.nan)] * k)
            self.pending_real.extend([False] * k)
            self.real_run = 0
            self.need_after = max(self.need_after, self.order, min(k, LEVEL_MAX))
        self.t_last = t_s
        if not self.pending_t:
            self._emit(out, [t_s], x[None], [True])
            return out, None
        self.pending_t.append(t_s)
        self.pending_x.append(x)
        self.pending_real.append(True)
        self.real_run += 1
        if self.real_run >= self.need_after:
            self._close(out)
        elif len(self.pending_t) >= CLUSTER_MAX:
            self._close(out, self._complete_part())
        return out, None

    def _complete_part(self) -> int | None:
        """How many held samples end with the cluster's last run of AR_ORDER real samples after a
        lost one (None: all of them; when there is no such run, all with what there is)."""
        if self.real_run >= self.order:
            return None
        real = np.array(self.pending_real)
        p = self.order
        for m in (np.flatnonzero(real[:-1] & ~real[1:]) + 1)[::-1].tolist():  # a run begins at m
            if m >= p and real[m - p:m].all():
                return m
        return None

    def flush(self) -> list:
        """End of the stream: fill what is held with what there is."""
        out: list = []
        self._close(out)
        return out

    def _close(self, out: list, upto: int | None = None) -> None:
        """Fill the held samples and send them out; only the first ``upto`` of them (the rest
        stays held) when given."""
        if not self.pending_t:
            return
        m = len(self.pending_t) if upto is None else upto
        xs = np.array(self.pending_x[:m])
        real = np.array(self.pending_real[:m])
        need = self.need_after if upto is None else _need_after(real, self.order)
        # The context before the cluster may hold fills of the cluster before it: unknowns here
        # too (solved again with this cluster, their new values not emitted), never exact data,
        # so that their errors enter this cluster's sd. A cluster closed at CLUSTER_MAX with one
        # real sample after its last lost run left fills 2 m/s^2 off (honest, large sd) that,
        # taken as exact context, put the next cluster's first fill 65 of its sigmas off (18 %
        # random loss, broadband vibration: a false block-test alarm split the rest).
        hist, hist_real = self.history, self.history_real
        n_ctx = min(max(self.order, min(need, self.context)), hist.shape[0])
        avail = min(self.context, hist.shape[0])  # rows since the last cut
        fills = np.flatnonzero(~hist_real[hist.shape[0] - n_ctx:])
        if fills.size:  # reach back so that the oldest fill in the context has `order` rows before it
            n_ctx = min(avail, max(n_ctx, n_ctx - int(fills[0]) + self.order))
        ctx = hist[hist.shape[0] - n_ctx:]  # not across a cut
        ctx_fill = ~hist_real[hist.shape[0] - n_ctx:]
        t = np.array(self.pending_t[:m])
        with np.errstate(all="ignore"):  # readings beyond any sensor's range may overflow
            sd = None
            if self.pending_linear:  # no model yet: straight lines between the neighbours
                filled = _linear(t, xs, real, t[0] - self.period_s, ctx[-1] if ctx.shape[0] else None)
            else:  # a full context (push() made sure), at least as many residuals as unknowns
                window = np.concatenate([ctx, xs])
                miss = np.concatenate([ctx_fill, ~real])
                filled = interpolate(np.where(miss[:, None], 0.0, window), miss, self.coef,
                                     local_level=True, resid_var=self.resid_var)
                filled, sd = filled[0][ctx.shape[0]:], filled[1][ctx.shape[0]:]
        if not np.isfinite(filled).all():  # then the last sample that arrived stands in
            filled = _hold(xs, real)
            sd = None
        if self.pending_linear or sd is None or not np.isfinite(sd[~real]).all():
            # no model (straight lines, or the nearest sample): a fill known only as a sample of
            # the stream around it, its scatter its 1-sigma
            sd = np.broadcast_to(_scatter(ctx, xs[real]), xs.shape)
        self.fill_sd.extend(sd[~real])
        xs = filled
        self.filled += int(np.count_nonzero(~real))
        t = self.pending_t[:m]
        self.pending_t, self.pending_x = self.pending_t[m:], self.pending_x[m:]
        self.pending_real = self.pending_real[m:]
        if not self.pending_t:
            self.real_run = 0
        self.need_after = _need_after(np.array(self.pending_real, dtype=bool), self.order)
        self._emit(out, t, xs, real.tolist())

    def take_fill_sd(self, k: int) -> np.ndarray:
        """The 1-sigma (k, 6) of the next k fills that went out (in their order)."""
        out = np.zeros((k, 6))
        for i in range(min(k, len(self.fill_sd))):
            out[i] = self.fill_sd.popleft()
        return out

    def _can_fill(self) -> bool:
        """A model (fitted now if it is due) and AR_ORDER samples of context before the gap; or
        no model yet: straight lines until there is one (at 20 % loss no 52 samples in a row
        ever arrive to fit it from)."""
        self._write_kept()
        self._refit(self.history)
        return self.coef is None or self.context >= self.order

    def _refit(self, history: np.ndarray) -> None:
        """A model when there is none or it is older than REFIT_S (kept when history is short)."""
        if self.coef is None or self.coef_age >= self.refit_after:
            fit = fit_ar(history, self.order, with_var=True)
            if fit is not None:
                (self.coef, self.resid_var), self.coef_age = fit, 0

    def _emit(self, out: list, t, xs: np.ndarray, real) -> None:
        out.extend(zip(t, xs, real, strict=True))
        self._remember(xs, np.asarray(real, dtype=bool))

    def _remember(self, xs: np.ndarray, real: np.ndarray | None = None) -> None:
        if self.kept:
            self._write_kept()
        cap, k = self.history_len, xs.shape[0]
        arrived = np.ones(k, dtype=bool) if real is None else real
        self.coef_age += k
        self.context += k
        if k >= cap:
            self._ring[:] = xs[-cap:]
            self._ring_real[:] = arrived[-cap:]
            self._ring_pos, self._ring_size = 0, cap
            return
        pos = self._ring_pos
        head = min(k, cap - pos)
        self._ring[pos:pos + head] = xs[:head]
        self._ring[:k - head] = xs[head:]
        self._ring_real[pos:pos + head] = arrived[:head]
        self._ring_real[:k - head] = arrived[head:]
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
        # where a step between two inputs is not one period (computed once: a pass per gap
        # over the rest of the batch would make a lossy log's replay quadratic)
        dt = np.diff(t_s)
        odd = np.flatnonzero((dt <= 0.0) | (np.rint(dt / self.period_s) > 1.5)) + 1
        k_odd = 0  # the next entry of odd to consider
        i = 0
        while i < n:
            if self._step_ok(float(t_s[i])):
                while k_odd < odd.shape[0] and odd[k_odd] <= i:
                    k_odd += 1
                j = int(odd[k_odd]) if k_odd < odd.shape[0] else n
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

    def _step_ok(self, t_s: float) -> bool:
        """Nothing held, and t_s one period after the newest sample in (nothing lost)."""
        last = self.t_last
        return last is not None and not self.pending_t and t_s > last and not self.missing_before(t_s)

    def take_clean(self, t_s: float, x: list[float]) -> bool:
        """The live path's usual case, without numpy: a sample that needs no filling is taken
        (True; it goes out as it is) or not (False: push() it)."""
        if not self._step_ok(t_s) or len(self.kept) >= KEPT_ROWS:
            return False
        self.t_last = t_s
        self.kept.append(x)
        return True


def _need_after(real: np.ndarray, order: int) -> int:
    """Real samples needed after the lost runs of a cluster (``real``: which arrived): as many as
    its longest run lost, at least ``order``, at most LEVEL_MAX."""
    runs = lost_runs(~real)
    longest = int(runs.max()) if runs.size else 0
    return max(order, min(longest, LEVEL_MAX))


def _scatter(ctx: np.ndarray, known: np.ndarray) -> np.ndarray:
    """Per channel, the standard deviation of the samples around a gap (the context before it and
    the cluster's own): the 1-sigma of a fill that no model predicts."""
    x = np.concatenate([ctx, known]) if ctx.shape[0] else known
    x = x[np.isfinite(x).all(axis=1)]
    if x.shape[0] < 2:
        return np.zeros(x.shape[1] if x.ndim == 2 else 6)
    with np.errstate(all="ignore"):  # readings beyond any sensor's range: inf, not a warning
        return x.std(axis=0, ddof=1)


def _hold(xs: np.ndarray, real: np.ndarray) -> np.ndarray:
    """Each missing row of xs set to the nearest row that arrived before it (after it for the
    first ones)."""
    idx = np.where(real, np.arange(real.shape[0]), -1)
    last = np.maximum.accumulate(idx)
    last[last < 0] = int(np.argmax(real))
    return xs[last]


def _linear(t: np.ndarray, xs: np.ndarray, real: np.ndarray, t_before: float,
            x_before: np.ndarray | None) -> np.ndarray:
    """The missing rows of xs on straight lines between their known neighbours (and the sample
    before the cluster, at t_before, when there is one)."""
    tk, xk = t[real], xs[real]
    if x_before is not None and np.isfinite(x_before).all():
        tk, xk = np.concatenate([[t_before], tk]), np.concatenate([x_before[None], xk])
    out = xs.copy()
    for c in range(xs.shape[1]):
        out[~real, c] = np.interp(t[~real], tk, xk[:, c])
    return out


def _join(parts_t, parts_x, parts_r) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    if not parts_t:
        return np.empty(0), np.empty((0, 6)), np.empty(0, bool)
    if len(parts_t) == 1:
        return parts_t[0], parts_x[0], parts_r[0]
    return np.concatenate(parts_t), np.concatenate(parts_x), np.concatenate(parts_r)
