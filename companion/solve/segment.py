"""Running statistics of one stationary segment in O(1) memory: tapered means and their covariance.

The mean gyro and specific-force vectors use a Tukey (cosine-edged) window so that vibration does
not leak in at either end; their covariance comes from batch means over Hann-tapered blocks.

Mean. Sample k of n gets the weight w_k = c(k) c(n - 1 - k), c(j) = (1 - cos(pi (j + 1/2) / L)) / 2
for j < L and 1 beyond (a Tukey window, Harris, Proc. IEEE 66(1) 1978, sec. V; its side lobes fall
as 1/f^3, a plain mean's as 1/f). The rising taper is known when a sample arrives; the falling one
applies to the newest L samples only, which are kept in a buffer, so the mean "as of now" is exact
for any n without storing the segment.

Covariance of the mean (batch means; e.g. Flyvbjerg & Petersen, J. Chem. Phys. 91, 461 (1989)).
Humps: Hann windows h of 2H samples every H samples (H = ``block_len``); with 50 % overlap they sum
to exactly 1 (constant overlap-add, Harris 1978 sec. V), so g consecutive humps form one block
whose weights u are a Tukey window: 1 inside, Hann half-ramps of H samples at both ends. Its mean
keeps vibration out (smooth ends) and weighs the interior uniformly, so the block means scatter as
the plain means of blocks of g H samples would, for white and for correlated noise alike. For
white noise of per-sample covariance S a block mean has covariance S sum(u^2) / sum(u)^2 with
sum(u) = g H and sum(u^2) = (g - 1/4) H; the scatter C of K block means therefore gives the
white-equivalent (long-run) covariance S_eff = C sum(u)^2 / sum(u^2), and the Tukey mean of the
segment has cov = S_eff sum(w^2) / sum(w)^2, times nu / (nu - 2) for the nu = K - 1 degrees of
freedom of the scatter (:func:`student_inflation`: the error in units of its own sigma then has
unit variance, however few blocks there are). Neighbouring blocks share one half-ramp (correlation
1/(8 g - 2) for white noise), which biases the scatter low by about 2 rho / K: negligible.
Assumption: the noise is stationary over the segment with correlation times below a block;
error slower than that (bias drift over the whole segment) is indistinguishable from a constant
bias and belongs to the residual-bias term of the estimator. When ``max_blocks`` blocks exist,
neighbours merge in pairs (g doubles): memory stays bounded and blocks grow with the segment.
With fewer than ``min_blocks`` blocks the white-noise formula with the per-sample variance is used
instead (vibration inflates it: conservative).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from companion._kernels import Kernel


def rising_taper(length: int) -> np.ndarray:
    """The cosine edge c(j) = (1 - cos(pi (j + 1/2) / L)) / 2, j = 0..L-1 (sums to L/2)."""
    j = np.arange(length, dtype=np.float64)
    return 0.5 * (1.0 - np.cos(np.pi * (j + 0.5) / length)) if length > 0 else j


def hann(length: int) -> np.ndarray:
    """Hann window h_i = (1 - cos(2 pi (i + 1/2) / b)) / 2 on b samples (no zeros).

    For even b, h_i + h_(i + b/2) = 1: humps overlapping by half sum to one.
    """
    i = np.arange(length, dtype=np.float64)
    return 0.5 * (1.0 - np.cos(2.0 * np.pi * (i + 0.5) / length))


class SegmentSummary(NamedTuple):
    """The segment as of its last added sample. SI units; covariances are of the means."""

    omega_b_rad_s: np.ndarray  # (3,) tapered mean gyro
    f_b_m_s2: np.ndarray  # (3,) tapered mean specific force
    cov_omega_rad2_s2: np.ndarray  # (3, 3) from the data only (noise), no bias
    cov_f_m2_s4: np.ndarray  # (3, 3)
    t_start_s: float  # first and last sample used, IMU clock
    t_end_s: float
    samples: int
    blocks: int  # block means behind the covariance (0: white-noise fallback)
    block_s: float  # their length, s (0 with the fallback)
    noise_model: str  # "batch means" or "white (short segment)"
    variance_factor: float  # sum(w^2) / sum(w)^2 of the Tukey weights (1/n for a plain mean)
    weight_sum: float = math.nan  # sum(w): what the mean of this segment weighs when joined

    @property
    def duration_s(self) -> float:
        return self.t_end_s - self.t_start_s


def student_inflation(dof: int) -> float:
    """nu / (nu - 2): the variance of Student's t with nu degrees of freedom (inf for nu <= 2).

    A covariance estimated from K block means has nu = K - 1 degrees of freedom, so an error in
    units of its own estimated sigma is t-distributed, not normal (Student 1908; e.g. Flyvbjerg &
    Petersen 1989 on the error of a batch-means error). Scaling the estimate by nu / (nu - 2)
    gives that standardised error unit variance. The tails stay t's: with 15 blocks (the first
    fix of a rest, 30 s of 2 s hops) an error beyond 4 of its sigmas is 1 in 760 with the plain
    estimate, 1 in 1400 scaled (a normal error: 1 in 16000). The factor is 1.4 with 8 blocks,
    1.07 to 1.03 with the 32 to 64 of a long rest."""
    return dof / (dof - 2.0) if dof > 2 else math.inf


def _hops(x: np.ndarray, nb: int, b: int) -> np.ndarray:
    """(nb b, 6) samples as a C-contiguous (b, nb, 6): hop j is [:, j, :].

    A reduction over axis 0 of this layout adds the b rows of every hop strictly in order,
    exactly as the reduction of that hop's own (b, 6) slice over axis 0 does, whatever nb is
    (the result of an add never depends on how the samples were split), and fast: the inner
    loop runs over nb x 6 values instead of 6.
    """
    return np.ascontiguousarray(x.reshape(nb, b, 6).transpose(1, 0, 2))


def _running(total: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """total + rows[0] + rows[1] + ..., added left to right (np.cumsum), as a loop would."""
    return np.cumsum(np.concatenate([total[None], rows]), axis=0)[-1]


def side_by_side(a: np.ndarray, b: np.ndarray) -> np.ndarray | None:
    """The (n, 6) read-only view [a | b] of two (n, 3) float64 arrays when they are the two halves
    of one array's rows (b's element [i, j] 24 bytes after a's, the same strides), else None.
    Every element of the view is an element of a or of b."""
    n = a.shape[0]
    if (a.shape != (n, 3) or b.shape != (n, 3) or a.dtype != np.float64 or b.dtype != np.float64
            or a.strides != b.strides or a.strides[1] != 8 or (n and a.strides[0] != 48)):
        return None
    if b.__array_interface__["data"][0] != a.__array_interface__["data"][0] + 24:
        return None
    return np.lib.stride_tricks.as_strided(a, shape=(n, 6), strides=(48, 8), writeable=False)


def rows_minus_ref(old: np.ndarray, w: np.ndarray, f: np.ndarray, ref: np.ndarray, lo: int,
                   hi: int) -> np.ndarray:
    """Rows lo..hi-1 of [old; [w f] - ref] as a fresh (hi - lo, 6) array: old (k, 6) as it is,
    then each new row minus ref (one rounding each, however w and f are laid out)."""
    k = old.shape[0]
    out = np.empty((hi - lo, 6))
    head = max(0, min(k, hi) - lo)
    out[:head] = old[lo:lo + head]
    a, z = max(lo, k) - k, hi - k
    if z > a:
        x = side_by_side(w, f)
        if x is not None:  # one pass over 6 values a row: numpy's loops over 3 are 3-4x slower
            np.subtract(x[a:z], ref, out=out[head:])
        else:
            np.subtract(w[a:z], ref[:3], out=out[head:, :3])
            np.subtract(f[a:z], ref[3:], out=out[head:, 3:])
    return out


def _hop_sums_numpy(old: np.ndarray, w: np.ndarray, f: np.ndarray, ref: np.ndarray, hops: int,
                    rise_w: np.ndarray, fall_w: np.ndarray,
                    var_from: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per hop of b = len(rise_w) rows of [old; [w f] - ref] (:func:`rows_minus_ref`), the first
    ``hops`` of them: the sums of x, rise_w x and fall_w x (hops, 6), and the per-sample variance
    of hops var_from on (hops - var_from, 6); each hop reduced as alone (:func:`_hops`). The
    reference of the compiled hop_sums (companion/solve/_kernel.c), tested equal to it bit for
    bit."""
    b = rise_w.shape[0]
    xt = _hops(rows_minus_ref(old, w, f, ref, 0, hops * b), hops, b)
    return (xt.sum(axis=0), (rise_w[:, None, None] * xt).sum(axis=0),
            (fall_w[:, None, None] * xt).sum(axis=0), xt[:, var_from:].var(axis=0))


def _hop_sums_kernel(old: np.ndarray, w: np.ndarray, f: np.ndarray, ref: np.ndarray, hops: int,
                     rise_w: np.ndarray, fall_w: np.ndarray,
                     var_from: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`_hop_sums_numpy` in C: one pass over each hop, reading old, w and f where they
    are (no joined copy, no transposed one)."""
    out = np.frombuffer(KERNEL.module.hop_sums(old, w, f, ref, rise_w, fall_w, hops, var_from),
                        np.float64).reshape(hops, 4, 6)
    return out[:, 0], out[:, 1], out[:, 2], out[var_from:, 3]


KERNEL = Kernel("companion.solve._kernel", ("hop_sums",))


def hop_sums(old: np.ndarray, w: np.ndarray, f: np.ndarray, ref: np.ndarray, hops: int,
             rise_w: np.ndarray, fall_w: np.ndarray,
             var_from: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`_hop_sums_numpy`, by the compiled kernel when it is on (the same floats)."""
    return (_hop_sums_kernel if KERNEL.on else _hop_sums_numpy)(old, w, f, ref, hops, rise_w,
                                                                 fall_w, var_from)


class SegmentStats:
    """Accumulates one rest segment; :meth:`add` any number of samples, :meth:`summary` any time.

    ``taper_len`` L and ``block_len`` H (the hop between humps) are in samples. Results depend only
    on the samples, never on how they were split across :meth:`add` calls (work is done in whole
    hops of H samples; all the hops of one call at once, each reduced exactly as it would be
    alone, and the running sums added in order).
    """

    def __init__(self, taper_len: int, block_len: int, *, sample_period_s: float,
                 max_blocks: int = 64, min_blocks: int = 8):
        if taper_len < 0 or block_len < 2:
            raise ValueError(f"need taper_len >= 0 and block_len >= 2, got {taper_len}, "
                             f"{block_len}")
        if max_blocks < 4 or max_blocks % 2:
            raise ValueError(f"max_blocks must be even and >= 4, got {max_blocks}")
        if not 2 <= min_blocks <= max_blocks // 2:
            raise ValueError(f"min_blocks must be in [2, max_blocks/2], got {min_blocks}")
        self.taper_len, self.block_len = taper_len, block_len
        self.sample_period_s = sample_period_s
        self.max_blocks, self.min_blocks = max_blocks, min_blocks
        self._taper = rising_taper(taper_len)
        hump = hann(2 * block_len)
        self._rise_w, self._fall_w = hump[:block_len], hump[block_len:]
        self._hump_sum = float(hump.sum())  # = H
        self._ramp_sq = float((self._rise_w**2).sum())  # sum of h^2 over one half-ramp
        self.n = 0
        self.n_real = 0  # of those, samples that arrived
        self.t_first_s = math.nan
        self.t_last_s = math.nan
        self._ref = np.zeros(6)  # first sample: keeps sums small (numerical conditioning)
        self._buf = np.empty((0, 6))  # samples from self._folded * b to n - 1, minus _ref
        self._done = 0  # base blocks whose Hann mean is in the batch means
        self._folded = 0  # base blocks whose Tukey-weighted sum is in _sum
        self._sum = np.zeros(6)
        self._w1 = 0.0
        self._w2 = 0.0
        self._complete: list[np.ndarray] = []  # block means (each of g humps)
        self._rise_pending: np.ndarray | None = None  # rising half of the newest hump
        self._open_sum = np.zeros(6)
        self._open_count = 0
        self._group = 1
        self._raw_var_sum = np.zeros(6)  # per-sample variance inside hops (fallback)

    def add(self, t_s: np.ndarray, omega_b_rad_s: np.ndarray, f_b_m_s2: np.ndarray,
            real: np.ndarray | None = None) -> None:
        """Samples in time order; ``real`` (bool, None: all) tells which arrived, the others
        being the gap filler's (companion.stream.gapfill): they keep the stream uniform, so that the
        vibration averages out of the means, and are not counted as samples."""
        t = np.asarray(t_s, dtype=np.float64)
        w = np.asarray(omega_b_rad_s, dtype=np.float64)
        f = np.asarray(f_b_m_s2, dtype=np.float64)
        n_new = t.shape[0]
        if t.ndim != 1 or w.shape != (n_new, 3) or f.shape != (n_new, 3):
            raise ValueError(f"need t (n,), omega (n, 3), f (n, 3); got {t.shape}, {w.shape}, "
                             f"{f.shape}")
        if n_new == 0:
            return
        if self.n == 0:
            self._ref = np.concatenate([w[0], f[0]])
            self.t_first_s = float(t[0])
        self.t_last_s = float(t[-1])
        old = self._buf
        self.n += n_new
        self.n_real += n_new if real is None else int(np.count_nonzero(real))
        b = self.block_len
        nb = self.n // b - self._done  # new hops for the batch means
        nf = min(self._done + nb, (self.n - self.taper_len) // b) - self._folded  # and the sum
        if nb > 0 or nf > 0:
            # the rows from hop _folded on are old then x - ref; one pass over their hops serves both
            m, lo = self._done + nb - self._folded, self._done - self._folded
            # the white-noise fallback of summary() reads the per-hop variance, and only while
            # there are fewer than min_blocks block means (merging leaves max_blocks / 2 >=
            # min_blocks: never again)
            var_from = lo if nb > 0 and len(self._complete) < self.min_blocks else m
            sums, rises, falls, var = hop_sums(old, w, f, self._ref, m, self._rise_w, self._fall_w,
                                               var_from)
            if nb > 0:
                self._base_blocks(rises[lo:], falls[lo:], var if var_from < m else None)
                self._done += nb
            if nf > 0:
                # past the taper the weights are 1: 1.0 * x is x, and b ones (or their squares)
                # sum to b exactly, so only the hops in the taper are weighed
                nt = min(nf, max(0, -(-self.taper_len // b) - self._folded))
                w1 = np.full(nf, float(b))
                w2 = w1.copy()
                sums = sums[:nf].copy()
                if nt:
                    wt = self._rise(np.arange(self._folded * b, (self._folded + nt) * b)).reshape(nt, b)
                    xt = _hops(rows_minus_ref(old, w, f, self._ref, 0, nt * b), nt, b)
                    sums[:nt] = (wt.T[:, :, None] * xt).sum(axis=0)
                    w1[:nt] = wt.sum(axis=1)
                    w2[:nt] = (wt * wt).sum(axis=1)
                self._sum = _running(self._sum, sums)
                self._w1 = float(_running(np.array(self._w1), w1))
                self._w2 = float(_running(np.array(self._w2), w2))
                self._folded += nf
        total = old.shape[0] + n_new
        cut = (self._folded * b) - (self.n - total)  # rows before hop _folded: done with
        self._buf = rows_minus_ref(old, w, f, self._ref, cut, total)

    def _rise(self, k: np.ndarray) -> np.ndarray:
        w = np.ones(k.shape[0])
        early = k < self.taper_len
        w[early] = self._taper[k[early]]
        return w

    def _base_blocks(self, rises: np.ndarray, falls: np.ndarray, var: np.ndarray | None) -> None:
        """New hops of H samples, as their rising- and falling-half-weighted sums (nb, 6) (falling
        half of the previous hump, rising half of the next) and, while summary()'s fallback may
        need it, their per-sample variance."""
        if var is not None:
            self._raw_var_sum = _running(self._raw_var_sum, var)
        if self._rise_pending is not None:
            humps = np.concatenate([self._rise_pending[None], rises[:-1]]) + falls
        else:
            humps = rises[:-1] + falls[1:]
        self._rise_pending = rises[-1]
        self._group_humps(humps)

    def _group_humps(self, humps: np.ndarray) -> None:
        """Sum g consecutive humps into one block mean (g doubles when max_blocks are full).

        Each open sum is added up left to right from 0.0, as one hump at a time would: whole
        groups of equal g at once through a leading zero row, then a sequential reduction.
        """
        pos, nh = 0, humps.shape[0]
        while pos < nh:
            g = self._group
            if self._open_count or nh - pos < g:  # fill the open group first
                take = min(g - self._open_count, nh - pos)
                self._open_sum = _running(self._open_sum, humps[pos:pos + take])
                self._open_count += take
                pos += take
                if self._open_count < g:
                    break
                self._close_blocks(self._open_sum[None] / (g * self._hump_sum))
                self._open_sum = np.zeros(6)
                self._open_count = 0
                continue
            r = min((nh - pos) // g, self.max_blocks - len(self._complete))
            h3 = humps[pos:pos + r * g].reshape(r, g, 6)
            sums = np.concatenate([np.zeros((r, 1, 6)), h3], axis=1).sum(axis=1)
            self._close_blocks(sums / (g * self._hump_sum))
            pos += r * g

    def _close_blocks(self, means: np.ndarray) -> None:
        self._complete.extend(means)
        if len(self._complete) >= self.max_blocks:
            c = self._complete
            self._complete = [0.5 * (c[i] + c[i + 1]) for i in range(0, len(c), 2)]
            self._group *= 2

    def _block_weights(self) -> tuple[float, float]:
        """sum(u) and sum(u^2) of the weights of one block of g humps (module docstring)."""
        g, h = self._group, self.block_len
        return g * self._hump_sum, (g - 1) * h + 2.0 * self._ramp_sq

    def block_scatter(self) -> tuple[np.ndarray, int, float] | None:
        """The block means' scatter in per-sample long-run units, whatever their number:
        (sum_k (b_k - b_mean)(b_k - b_mean)^T sum(u)^2 / sum(u^2) (6, 6), K, rho), rho the
        correlation of neighbouring blocks for white noise, 1 / (8 g - 2) (they share one
        half-ramp: module docstring). None with fewer than 2 block means."""
        nblk = len(self._complete)
        if nblk < 2:
            return None
        means = np.asarray(self._complete)
        d = means - means.mean(axis=0)
        u1, u2 = self._block_weights()
        return ((d[:, :, None] * d[:, None, :]).sum(axis=0) * (u1 * u1 / u2), nblk,
                1.0 / (8.0 * self._group - 2.0))

    def summary(self) -> SegmentSummary:
        """Means and their covariance as of the newest sample; ValueError when empty."""
        if self.n == 0:
            raise ValueError("segment is empty: no samples were added")
        start = self._folded * self.block_len
        k = np.arange(start, self.n)
        w = self._rise(k) * self._rise(self.n - 1 - k)  # falling taper on the newest L samples
        total = self._sum + (w[:, None] * self._buf).sum(axis=0)
        w1 = self._w1 + float(w.sum())
        w2 = self._w2 + float((w * w).sum())
        mean = self._ref + total / w1
        factor = w2 / (w1 * w1)
        nblk = len(self._complete)
        if nblk >= self.min_blocks:
            scatter, _, _ = self.block_scatter()  # in per-sample long-run units
            cov = scatter / (nblk - 1) * factor * student_inflation(nblk - 1)
            g, h = self._group, self.block_len
            model, blocks = "batch means", nblk
            block_s = g * h * self.sample_period_s
        else:
            if self._done:
                per_sample = self._raw_var_sum / self._done
            else:
                per_sample = self._buf.var(axis=0) if self._buf.shape[0] > 1 else np.full(6, np.inf)
            cov = np.diag(per_sample) * factor
            model, blocks, block_s = "white (short segment)", 0, 0.0
        return SegmentSummary(
            weight_sum=w1,
            omega_b_rad_s=mean[:3].copy(),
            f_b_m_s2=mean[3:].copy(),
            cov_omega_rad2_s2=cov[:3, :3].copy(),
            cov_f_m2_s4=cov[3:, 3:].copy(),
            t_start_s=self.t_first_s,
            t_end_s=self.t_last_s,
            samples=self.n_real,
            blocks=blocks,
            block_s=block_s,
            noise_model=model,
            variance_factor=factor,
        )


class PiecewiseStats:
    """A rest whose stream stopped inside it (a gap too long to fill, an outage): one
    :class:`SegmentStats` per stretch, each Tukey-tapered at its own ends, since an edge that is
    not tapered lets vibration into the mean (a plain sum of a sinusoid does not vanish).

    Joined: the mean weighted by each piece's sum of taper weights W_p. The pieces are one
    sensor in one vibration environment: one per-sample long-run covariance S_eff serves them
    all, pooled from the block scatters of every piece with at least 2 block means (each by its
    K_p - 1 degrees of freedom, its expectation for white noise divided out; with Student's
    factor for their sum: module docstring) once they add up to the min_blocks - 1 of one
    segment, else the white-noise formula of the piece that weighs most; the joined mean has
    cov = S_eff sum_p w2_p / W^2. (Through bursty loss the pieces of a rest had 5-7 blocks each:
    when only pieces of min_blocks counted, S_eff came from the 8 of one piece, its correlations
    -0.65 to -0.79 for independent axes, and the outage test split two quiet rests.) (One
    piece's scatter alone had that piece's few degrees of freedom: through 5 % bursty loss, half
    the lossy fixes of a rest had a smaller sigma than the intact one.) (Each piece's own
    estimate would not do: a short piece falls back to the per-sample variance, vibration
    included, and 60 short pieces made a 3.5 km fix look like 420 km.)
    """

    def __init__(self, make) -> None:
        self._make = make  # () -> a fresh SegmentStats
        self.pieces = [make()]

    @property
    def n(self) -> int:
        return sum(p.n for p in self.pieces)

    @property
    def n_real(self) -> int:
        return sum(p.n_real for p in self.pieces)

    @property
    def t_first_s(self) -> float:
        return next((p.t_first_s for p in self.pieces if p.n), math.nan)

    @property
    def t_last_s(self) -> float:
        return next((p.t_last_s for p in reversed(self.pieces) if p.n), math.nan)

    def add(self, t_s, omega_b_rad_s, f_b_m_s2, real=None) -> None:
        self.pieces[-1].add(t_s, omega_b_rad_s, f_b_m_s2, real)

    def split(self) -> None:
        """The stream stopped: what follows is a new piece."""
        if self.pieces[-1].n:
            self.pieces.append(self._make())

    def summary(self) -> SegmentSummary:
        parts = [p.summary() for p in self.pieces if p.n]
        if not parts:
            raise ValueError("segment is empty: no samples were added")
        parts = [q for q in parts if q.weight_sum > 0] or parts[-1:]  # all taper: nothing to add
        if len(parts) == 1:
            return parts[0]
        weights = np.array([q.weight_sum for q in parts])
        total = float(weights.sum())
        share = weights / total
        omega = sum(a * q.omega_b_rad_s for a, q in zip(share, parts, strict=True))
        f = sum(a * q.f_b_m_s2 for a, q in zip(share, parts, strict=True))
        factor = sum(q.variance_factor * q.weight_sum**2 for q in parts) / total**2
        noise = max(parts, key=lambda q: (np.isfinite(q.cov_omega_rad2_s2).all(), q.blocks, q.weight_sum))
        scatters = [b for b in (p.block_scatter() for p in self.pieces if p.n)
                    if b is not None and np.isfinite(b[0]).all()]
        nu = sum(k - 1 for _, k, _ in scatters)
        if nu >= self.pieces[0].min_blocks - 1:  # every piece's block scatter, K_p - 1 each
            # E[scatter_p] = S_eff (K_p - 1)(1 - 2 rho_p / K_p) for white noise whose neighbouring
            # blocks correlate by rho_p (sum_k Var(b_k) - K Var(mean b)): a 17 % low variance for
            # a piece of 2 blocks, 4 % for 8; divided out (correlated noise has a larger rho,
            # tones a smaller: the white one is the least correction the data can need)
            s_eff = sum(b for b, _, _ in scatters) / sum((k - 1) * (1.0 - 2.0 * rho / k)
                                                         for _, k, rho in scatters)
            s_w, s_f = s_eff[:3, :3], s_eff[3:, 3:]
            scale, blocks, model = factor * student_inflation(nu), nu + 1, "batch means"
        else:  # S_eff = cov / variance_factor of the piece with the most samples (white)
            s_w, s_f, blocks = noise.cov_omega_rad2_s2, noise.cov_f_m2_s4, noise.blocks
            scale, model = factor / noise.variance_factor, noise.noise_model
        return SegmentSummary(
            omega_b_rad_s=omega, f_b_m_s2=f, cov_omega_rad2_s2=s_w * scale,
            cov_f_m2_s4=s_f * scale, t_start_s=parts[0].t_start_s,
            t_end_s=parts[-1].t_end_s, samples=sum(q.samples for q in parts), blocks=blocks,
            block_s=noise.block_s, noise_model=f"{model} ({len(parts)} pieces)",
            variance_factor=factor, weight_sum=total)


def shrink_correlations(cov: np.ndarray, dof: int) -> np.ndarray:
    """A covariance estimated with ``dof`` degrees of freedom, its correlations shrunk toward
    zero: (1 - lam) cov + lam diag(cov), the variances kept.

    lam = sum_(i<j) Var(r_ij) / sum_(i<j) r_ij^2, clipped to [0, 1]: the intensity of Schaefer &
    Strimmer (Stat. Appl. Genet. Mol. Biol. 4(1), art. 32, 2005; their target "D", diagonal with
    unequal variances), with the normal-theory variance of a sample correlation,
    Var(r) = (1 - r^2)^2 / dof (Fisher). Correlations the size of their own sampling noise go,
    real ones (far beyond it) stay. Why: the quadratic form d^T C^-1 d weighs each direction by
    the inverse of its estimated variance, and the smallest eigenvalues of a covariance estimated
    from few samples are biased low (eigenvalue spreading; Ledoit & Wolf, J. Multivar. Anal.
    88(2), 2004), so the form is too large in those directions. dof <= 0 or a zero variance:
    cov as it is."""
    c = np.asarray(cov, dtype=np.float64)
    sd = np.sqrt(np.diag(c))
    if dof <= 0 or not np.all(sd > 0) or not np.all(np.isfinite(c)):
        return c
    r = (c / np.outer(sd, sd))[np.triu_indices(c.shape[0], 1)]
    spread = float((r * r).sum())
    if spread == 0.0:
        return c
    lam = min(1.0, float(((1.0 - r * r) ** 2).sum()) / dof / spread)
    return (1.0 - lam) * c + lam * np.diag(np.diag(c))


def outage_statistic(pre: SegmentSummary, omega_b_rad_s: np.ndarray, f_b_m_s2: np.ndarray,
                     fill_sd: np.ndarray | None = None) -> float:
    """Did the vehicle move while the stream was silent? The means after an outage against the
    rest before it: chi-square with 6 degrees of freedom when it did not.

    After: a Hann-weighted mean of the n samples (vibration leaks in as 1/f^3, not 1/f), whose
    covariance is S_eff sum(h^2) / sum(h)^2 for the per-sample long-run covariance S_eff of the
    rest (its batch means, cov / variance_factor: module docstring). Before: the segment's
    tapered mean with its own covariance. Independent, so the difference has the sum of both.
    Gyro and specific force are tested apart (their cross-covariance is not kept) and added.

    The covariance of batch means has K - 1 degrees of freedom, and through bursty loss a rest
    is many short pieces whose pooled covariance has few (PiecewiseStats): its correlations are
    shrunk toward zero by their own sampling noise (:func:`shrink_correlations`). With 11 batch
    means, correlations of -0.44 and -0.61 between independent accelerometer axes made a quiet
    rest 110 chi-square units off where the variances alone give 22 (seed 378 of
    tests/helpers_operation.py; the threshold is 38). Monte Carlo (3 independent axes per part,
    chi-square(6) at 1e-6): the false alarms per outage fall from 2.4 % to 0.4 % with 8 batch
    means, from 0.6 % to 0.1 % with 11, 0.13 % to 0.03 % with 16, and a displacement of
    noncentrality 64 (a 1 deg turn of a tactical-grade rest tilted 3 deg) is still seen as often
    (86 %, 90 %, 93 % against 89 %, 91 %, 93 %). The price: where two axes really correlate by
    0.9, a displacement along their weakest direction is seen less often (24 % against 91 % with
    11 batch means); sensor noise after batch means is not like that. A turn about the true
    vertical leaves the specific force as it was: only the gyro sees it (the Earth rate's
    horizontal part turned, ~1e-6 rad/s per degree), neither test can in one second.

    fill_sd: (n, 6) the 1-sigma of each fill's error among the samples after (0 where one
    arrived; companion.stream.gapfill). Fills are not data: their share of the Hann mean, at most
    sum_j h_j sd_j / sum(h) in 1-sigma whatever their correlation, adds to its variance (a window
    of 80 fills in 100 samples of a tone-vibrated gyro made a quiet rest 870 chi-square units off).
    """
    w = np.asarray(omega_b_rad_s, dtype=np.float64)
    f = np.asarray(f_b_m_s2, dtype=np.float64)
    n = w.shape[0]
    if n < 2:
        return math.inf
    h = hann(n)
    h_factor = float((h * h).sum() / h.sum() ** 2)
    stat = 0.0
    fill = np.zeros(6) if fill_sd is None else h @ np.asarray(fill_sd, dtype=np.float64) / h.sum()
    dof = pre.blocks - 1  # the white fallback (blocks 0) is diagonal: nothing to shrink
    for before, cov, after, sd in ((pre.omega_b_rad_s, pre.cov_omega_rad2_s2, w, fill[:3]),
                                   (pre.f_b_m_s2, pre.cov_f_m2_s4, f, fill[3:])):
        mean = h @ after / h.sum()
        v = shrink_correlations(cov, dof) * (1.0 + h_factor / pre.variance_factor) + np.diag(sd * sd)
        # the float32 resolution of the readings bounds the noise from below (noiseless inputs)
        v = v + np.diag((np.abs(before) * 2.0**-24) ** 2 + 1e-30)
        d = mean - before
        try:
            stat += float(d @ np.linalg.solve(v, d))
        except np.linalg.LinAlgError:
            return math.inf
    return stat if math.isfinite(stat) else math.inf
