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
  hysteresis: leaving rest takes one sample, entering it takes J quiet blocks: a gap of lost
  samples (:meth:`StationarityDetector.resume`) drops the block being filled (y changed
  unobserved in it), and a ring across a gap must also pass a join test: no trend either side,
  each block within the other side's mean (Acquisition._joins; a ring across a gap passed in a
  braking).
* r and s^2 are then refined from the blocks of this rest older than the edge trim (a sliding
  ``reference_s``), so slow drift is followed and the onset of motion never enters them.
* A second, slower test runs at each block end at rest: the block mean of y against r, scaled by
  the measured scatter of the rest's block means (chi-square 6 dof, same false-alarm probability,
  inflated by 1 + 2 sqrt(2 / K) for a scatter known from only K blocks; while r is still the
  mean of the J settle blocks, its own variance is added to the block mean's). Vibration that
  the short trapezoid cannot remove (aliased to a few Hz in a 50 Hz stream) averages out over a block, a
  sustained acceleration does not: the per-sample test stays fast, this one stays sensitive.
  Until the rest has MIN_BLOCK_TEST_BLOCKS blocks of its own, the scatter of the previous rest is
  used, if the within-block noise is no more than PRIOR_NOISE_RATIO times what it was then (same
  vibration environment): a block-mean variance cannot be learnt from one second of data.

* Lost samples filled by companion.stream.gapfill are not data. Each comes with the 1-sigma of its
  error (the AR interpolation's least-squares covariance), run through the same trapezoid:
  Y_sd,k = sum_j w_j sd_(k-j) bounds the 1-sigma of what the fills add to y_k whatever their
  correlation (the 1-sigma of a sum is at most the sum of the 1-sigmas). The per-sample test
  divides each channel by s^2 + Y_sd^2 instead of s^2, the block test adds the square of the
  block mean of Y_sd to the block mean's variance. Where no fill is in the window both are the
  tests above, bit for bit. (Taken as samples, 8 fills of a quiet gyro on a level 2.5 of its
  sigmas off were motion, and blocks with half their samples filled under broadband vibration
  failed the block test: bursty loss split rests.)

How it is computed. The state lives in small parts with one job each (companion.detect.parts):
:class:`~companion.detect.parts.LowPass` (the trapezoid), :class:`~companion.detect.parts.
Acquisition` (the settle ring and its tests), :class:`~companion.detect.parts.RestReference`
(r, s^2 and the sliding window behind them) and :class:`~companion.detect.parts.BlockTest` (the
block-mean test and its prior); the detector owns the rest/motion state, the sample count and
the block being filled. :meth:`StationarityDetector.step` is the reference: one sample, and the
parts' scalar ``update`` when a block completes (the live path). :meth:`StationarityDetector.
process` takes arrays (replay) and hands runs of complete blocks to the parts' many-block
counterparts: the block moments from exact integer sums and correctly rounded quotients, the
sliding reference as cumulative sums over the block moments, the per-sample test bounded per block
from the block's extremes, the acquisition test bounded from the safe side on every window. Blocks
where something may be decided (a transition, or a bound that cannot rule one out) go through the
same per-block code as step(); everything else is the same arithmetic in the same order, so both
give the same decisions and the same state, bit for bit: tests/test_stationarity.py compares
their :meth:`~StationarityDetector.snapshot` (every part's state, by name) on any batch split.

Limits. Inertial sensors cannot see them: constant velocity looks exactly like rest, and a turn
steadier and slower than ``max_rate_deg_s`` passes the acquisition test (the estimator's
Earth-rate consistency check, companion.solve.estimate, catches the latter). And in the first rest of a
run, strong vibration that the trapezoid passes (aliased below ~10 Hz) hides slow accelerations
from the per-sample test until the block test has its own scatter (MIN_BLOCK_TEST_BLOCKS blocks):
lengthen ``[detector] window_s`` (0.3 s) for such a vehicle.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from companion.detect.parts import (
    INITIAL_VARIANCE_INFLATION,
    MIN_BLOCK_TEST_BLOCKS,
    MIN_REFERENCE_BLOCKS,
    PRIOR_NOISE_RATIO,
    SETTLE_REJECT_PROBABILITY,
    Acquisition,
    BlockTest,
    DetectorConfig,
    LowPass,
    NoiseModel,
    RestReference,
    RestStart,
)
from companion.detect.stats import (
    _ACCEL_SCALE,
    _GYRO_SCALE,
    ACCEL_CLIP_M_S2,
    ACCEL_QUANTUM_M_S2,
    GYRO_CLIP_RAD_S,
    GYRO_QUANTUM_RAD_S,
    INT16_SATURATION_LSB,
    MAX_BLOCK_LEN,
    MAX_HALF_WINDOW,
    _ManyMoments,
    _moments_many,
    _pymax,
    _round_div,
    _sum_channels,
    block_moments,
    block_moments_many,
    chi2_isf,
    chi2_sf,
    quantize,
    trapezoid_weights,
)

__all__ = [
    "ACCEL_CLIP_M_S2", "ACCEL_QUANTUM_M_S2", "GYRO_CLIP_RAD_S", "GYRO_QUANTUM_RAD_S",
    "INITIAL_VARIANCE_INFLATION", "INT16_SATURATION_LSB", "MAX_BLOCK_LEN", "MAX_HALF_WINDOW",
    "MIN_BLOCK_TEST_BLOCKS", "MIN_REFERENCE_BLOCKS", "PRIOR_NOISE_RATIO",
    "SETTLE_REJECT_PROBABILITY", "DetectorConfig", "LowPass", "StationarityDetector", "Transition",
    "_round_div", "block_moments", "block_moments_many", "chi2_isf", "chi2_sf", "quantize",
    "trapezoid_weights",
]

# Array path: runs of complete blocks are processed at once (see StationarityDetector._fast).
FAST_MIN_BLOCKS = 4  # fewer complete blocks in a batch: the per-block path is as cheap
FAST_MIN_HORIZON = 32  # blocks looked ahead at first and after a decision, doubling after each
FAST_MAX_HORIZON = 2048  # and at most (memory: 6 x 2048 x block_len values per array)


class Transition(NamedTuple):
    """A decision of the detector. Indices count samples since the detector was created.

    kind: "rest" (rest acquired at ``index``; the rest began at ``onset_index``), "moving" (the
    first verdict after start-up is "not at rest"), "motion" (a rest ended: ``index`` is the first
    moving sample, the one that triggered the decision).
    """

    kind: str
    index: int
    onset_index: int



# ----------------------------------------------------------------------------- the detector


def _statistic(y: np.ndarray, r_col: np.ndarray, a_col: np.ndarray) -> np.ndarray:
    """D_k of samples y (6, n) int64 against r, 1/s^2 (6, 1): the operations of step() in its
    order, ((d*d)*a) per channel, then summed channel 0, 1, .., 5 left to right, so both paths
    agree to the last bit (numpy converts int64 to float64 as int - float does in step())."""
    d = y - r_col
    return _sum_channels(list(d * d * a_col))


def _fill_statistic(y: np.ndarray, r_col: np.ndarray, s2_col: np.ndarray,
                    ys: np.ndarray) -> np.ndarray:
    """D_k of samples y (6, n) whose windows hold fills: each channel's deviation over its noise
    s^2 plus the fills' share, (Y_sd)^2 (:meth:`StationarityDetector.step`'s order of operations:
    (d*d) / (s^2 + q*q) per channel, summed channel 0, 1, .., 5)."""
    d = y - r_col
    q = ys.astype(np.float64)
    return _sum_channels(list(d * d / (s2_col + q * q)))


def _quantize_sd(sd: np.ndarray) -> np.ndarray:
    """Fills' 1-sigma (n, 6) as fixed-point channels (6, n) int64 (the quanta of :func:`quantize`,
    truncated; non-finite or beyond the clip limits: the clip limit)."""
    x = np.asarray(sd, dtype=np.float64).T.copy()
    x[:3] = np.where(x[:3] <= GYRO_CLIP_RAD_S, x[:3], GYRO_CLIP_RAD_S) * _GYRO_SCALE
    x[3:] = np.where(x[3:] <= ACCEL_CLIP_M_S2, x[3:], ACCEL_CLIP_M_S2) * _ACCEL_SCALE
    return x.astype(np.int64)


def _block_statistic(y3: np.ndarray, r: np.ndarray, a: np.ndarray) -> np.ndarray:
    """D_k of blocks (6, K, B) under their own r, 1/s^2 (K, 6): :func:`_statistic`'s
    operations in its order, one channel at a time."""
    terms = []
    for c in range(6):
        d = y3[c] - r[:, c:c + 1]  # int64 - float64: the cast of astype, then -
        d *= d
        d *= a[:, c:c + 1]
        terms.append(d)
    return _sum_channels(terms)


class StationarityDetector:
    """Streaming rest/motion decisions; feed it with :meth:`process` (arrays) or :meth:`step`.

    It composes the parts of companion.detect.parts (module docstring, "How it is computed")
    and owns only the rest/motion ``state``, the sample count ``n``, ``forced_count`` and the
    block being filled. :meth:`step` is the reference; :meth:`process` runs the same arithmetic
    (exact integers up to the per-sample float test, which is written out in the same order in
    both), so any mix of them on any batch split gives the same decisions and :meth:`snapshot`,
    bit for bit. Its cost per sample is well below a microsecond.
    """

    def __init__(self, cfg: DetectorConfig):
        self.cfg = cfg
        m = cfg.half_window
        self.noise = NoiseModel(m, cfg.block_len, cfg.gyro_lsb_rad_s, cfg.accel_lsb_m_s2)
        self.lowpass = LowPass(m)
        self._gamma = chi2_isf(cfg.false_alarm, 6)  # per-sample test: chi-square, 6 dof
        self.acquisition = Acquisition(cfg, self.noise)
        self.reference = RestReference(cfg.trim_blocks, cfg.reference_blocks, self.noise)
        self.block_test = BlockTest(self._gamma)  # the same false-alarm probability per block
        # 0.0 = float fields, no saturation test
        self._sat_gyro = INT16_SATURATION_LSB * cfg.gyro_lsb_rad_s
        self._sat_accel = INT16_SATURATION_LSB * cfg.accel_lsb_m_s2
        self._delay = 2 * m - 2  # the trapezoid's window, less one sample
        # The fills' 1-sigma through the same trapezoid: Y_sd,k = sum_j w_(k-j) sd_j bounds the
        # 1-sigma of what the fills add to y_k, however their errors correlate (the 1-sigma of a
        # sum is at most the sum of the 1-sigmas). Zero where the window holds no fill.
        self.fill_lowpass = LowPass(m)
        self._fill_left = 0  # samples until the fill low-pass is zero again (2M after a fill)
        self._blk_fill = [0] * 6  # sum of Y_sd over the block being filled
        self.state = "waiting"
        self.n = 0  # samples seen
        self.forced_count = 0  # samples forced to "motion" (saturated or beyond the clip limits)
        self._first_valid = self._delay  # first sample whose trapezoid window is full
        self._resumed = 0  # index of the first sample after the newest gap (resume())
        # the block being filled: arrays from process(), rows from step(), in order
        self._blk_arrays: list[np.ndarray] = []
        self._blk_rows: list[tuple[int, ...]] = []
        self._blk_len = 0
        self._blk_forced = False
        self._horizon = FAST_MIN_HORIZON  # blocks the array path looks ahead (speed only)

    # ------------------------------------------------------------------ public views

    @property
    def gamma(self) -> float:
        return self._gamma

    @property
    def _ring(self):  # tests/test_pipeline.py bounds the memory through len(detector._ring)
        return self.reference.ring

    def rest_mean_si(self) -> np.ndarray:
        """Rest mean of the low-passed (gyro rad/s, accel m/s^2), 6 values; valid at rest."""
        return np.array([r * k for r, k in zip(self.reference.r, self.noise.to_si, strict=True)])

    def rest_sigma_si(self) -> np.ndarray:
        """1-sigma of the low-passed signal at rest per channel (the test's noise scale)."""
        return np.array([math.sqrt(s) * k
                         for s, k in zip(self.reference.s2, self.noise.to_si, strict=True)])

    def snapshot(self) -> dict:
        """Everything a later decision depends on, by name, as plain values: the per-sample and
        the array path must leave the same (tests/test_stationarity.py compares them)."""
        block = [*self._blk_arrays]
        if self._blk_rows:
            block.append(np.asarray(self._blk_rows, dtype=np.int64).T)
        return {
            "state": self.state, "n": self.n, "first_valid": self._first_valid,
            "resumed": self._resumed,
            "forced_count": self.forced_count,
            "block": {"y": np.concatenate(block, axis=1).tolist() if block else [],
                      "len": self._blk_len, "forced": self._blk_forced, "fill": list(self._blk_fill)},
            "lowpass": self.lowpass.snapshot(), "fill_lowpass": self.fill_lowpass.snapshot(),
            "acquisition": self.acquisition.snapshot(),
            "reference": self.reference.snapshot(), "block_test": self.block_test.snapshot(),
        }

    # ------------------------------------------------------------------ the reference: one sample

    def step(self, w0: float, w1: float, w2: float, f0: float, f1: float,
             f2: float, sd: list[float] | None = None) -> Transition | None:
        """One sample (rad/s, m/s^2): the same decision :meth:`process` makes for it. sd: the
        sample is a fill (companion.stream.gapfill), with this 1-sigma (6 values) of its error.

        The quantiser, the trapezoid (LowPass.step) and the test are written out inline: this is
        the live path, one call per IMU sample.
        """
        ys = None
        if sd is not None or self._fill_left:
            if sd is not None:
                cg, ca = GYRO_CLIP_RAD_S, ACCEL_CLIP_M_S2
                q = [int((v if v <= cg else cg) * _GYRO_SCALE) for v in sd[:3]]
                q += [int((v if v <= ca else ca) * _ACCEL_SCALE) for v in sd[3:]]
            else:
                q = [0] * 6
            if any(q):
                self._fill_left = 2 * self.cfg.half_window
            elif self._fill_left:
                self._fill_left -= 1
            ys = self.fill_lowpass.step(*q)
            if not any(ys):
                ys = None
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
        y0, y1, y2, y3, y4, y5 = self.lowpass.step(v0, v1, v2, v3, v4, v5)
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
        if ys is not None:
            self._blk_fill = [b + v for b, v in zip(self._blk_fill, ys, strict=True)]
        tr = None
        if self.state == "rest" and ys is not None:  # fills in the window: their share added
            ref = self.reference
            r, s2 = ref.r, ref.s2
            d, q = y0 - r[0], float(ys[0])
            stat = d * d / (s2[0] + q * q)
            d, q = y1 - r[1], float(ys[1])
            stat = stat + d * d / (s2[1] + q * q)
            for c, yc in ((2, y2), (3, y3), (4, y4), (5, y5)):
                d, q = yc - r[c], float(ys[c])
                stat += d * d / (s2[c] + q * q)
            if stat > self._gamma or forced:
                self._enter_motion()
                tr = Transition("motion", idx, idx)
        elif self.state == "rest":  # Skog's test: D_k = sum_c (y_c - r_c)^2 / s_c^2 > gamma
            ref = self.reference
            r, a = ref.r, ref.a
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

    def _finish_block(self) -> Transition | None:
        """A complete block: the parts' scalar updates (rest: block test, then the reference;
        otherwise: acquisition)."""
        if self._blk_rows:
            self._blk_arrays.append(np.asarray(self._blk_rows, dtype=np.int64).T)
        block = (self._blk_arrays[0] if len(self._blk_arrays) == 1
                 else np.concatenate(self._blk_arrays, axis=1))
        forced = self._blk_forced
        fill = self._blk_fill
        self._blk_arrays, self._blk_rows, self._blk_len, self._blk_forced = [], [], 0, False
        self._blk_fill = [0] * 6
        mu, var, var_line = block_moments(block)
        if self.state == "rest":
            # the fills' share of the block mean: its 1-sigma at most the block mean of Y_sd
            b = self.cfg.block_len
            fill_var = [(v / b) ** 2 for v in fill] if any(fill) else None
            if self.block_test.fails(mu, self.reference.r, forced, fill_var, self.reference.r_var):
                self._enter_motion()
                return Transition("motion", self.n - 1, self.n - 1)
            weights = self.reference.update(mu, var)
            if weights is not None:
                self.block_test.learn(weights)
            return None
        rest = self.acquisition.update(mu, var, var_line, forced, self.n - self.cfg.block_len,
                                       self._resumed)
        if rest is not None:
            self._enter_rest(rest)
            return Transition("rest", self.n - 1, max(0, self.acquisition.onset))
        if self.state == "waiting" and self.acquisition.ready:
            self.state = "moving"
            return Transition("moving", self.n - 1, self.n - 1)
        return None

    def _enter_rest(self, rest: RestStart) -> None:
        self.state = "rest"
        self.reference.start(rest)
        self.block_test.start(rest.within)

    def _enter_motion(self) -> None:
        self.state = "moving"
        self.acquisition.clear()
        self.reference.clear()
        self.block_test.clear()

    def resume(self) -> None:
        """The stream goes on after a gap of lost samples: the low-pass starts afresh (its window
        would join the two sides), the rest and its statistics are kept, and the next 2M - 2
        samples only fill the window (no decision, nothing in the blocks).

        The block being filled is dropped: its samples before the gap and those after it are no
        block. Its straight-line fit would take the change of y across the gap for noise, and
        the acquisition test pools that noise over its J blocks: one such block (6 samples
        before a 0.36 s gap, 19 after it, in the last second of a braking) tripled its
        within-block variance, the test passed at q = 41.8 for 42.3 where the lossless stream
        gave q > 400 at every block end of the braking, and the rest began 3.5 s early with
        the braking in its mean (bursty loss, seed 2189 of tests/helpers_operation.py). Its
        samples did pass the per-sample test.

        The settle ring keeps its blocks, but a ring across a gap must pass a join test as well
        (Acquisition._joins): rest is J quiet blocks, and a ring across a gap holds blocks from
        before and after an unobserved stretch in which y may have kept changing. Two blocks at
        the bottom of a braking's deceleration and two after a 0.36 s gap, on its way back up,
        agree within the ride's shake (a V that the blocks missing in the gap would have shown);
        the rest began 2.5 s before the stop and its first s^2 (2 x the ring's peak) held the last
        0.65 m/s^2 of the braking inside the per-sample bound (tests/test_braking_rest.py). That
        cure emptied the ring at every gap, so a rest waited for J blocks after the last gap: at
        15-20 % bursty loss gaps come every second and rests began 3-6 s late (seeds 172, 370,
        411 and 2221 of tests/helpers_operation.py). The join test asks of each side of a gap
        that it has no trend and that each of its blocks agrees with the other side's mean
        (tests/test_rest_after_gap.py, and the braking sweep of tests/test_braking_rest.py).
        The samples before the newest gap must lie in the rest's edge trim, so a ring of single
        blocks each cut off by the next gap still waits for the gaps to end."""
        self.lowpass.reset()
        self.fill_lowpass.reset()
        self._fill_left = 0
        self._first_valid = self.n + self._delay
        self._blk_arrays, self._blk_rows, self._blk_len, self._blk_forced = [], [], 0, False
        self._blk_fill = [0] * 6
        self._resumed = self.n

    def restart(self) -> None:
        """Forget the rest: acquire it afresh from the next blocks (the vehicle may have moved
        while the stream was silent)."""
        self._enter_motion()

    # ------------------------------------------------------------------ the array path

    def process(self, omega_b_rad_s: np.ndarray, f_b_m_s2: np.ndarray,
                fill_sd: np.ndarray | None = None) -> list[Transition]:
        """Run the detector over (n, 3) arrays (rad/s, m/s^2); returns the transitions in order.
        fill_sd: (n, 6) the 1-sigma of each sample's error if it is a fill (companion.stream.gapfill),
        0 where it arrived (None: every sample arrived)."""
        v, forced = quantize(omega_b_rad_s, f_b_m_s2, self.cfg.gyro_lsb_rad_s,
                             self.cfg.accel_lsb_m_s2)
        self.forced_count += int(np.count_nonzero(forced))
        y = self.lowpass.run(v)
        ys = self._fill_run(fill_sd, y.shape[1])
        has_fill = ys.any(axis=0) if ys is not None else None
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
                done = self._fast(y, forced, i, k, has_fill)
                if done is None:  # beyond the exact range: these blocks one by one
                    per_block_until = i + k * b
                    continue
                i += done * b
                if done == k:
                    if k == self._horizon:
                        self._horizon = min(2 * k, FAST_MAX_HORIZON)
                    continue
                self._horizon = FAST_MIN_HORIZON  # block i may decide: the per-block path
            # the per-block path: samples up to the block's end, the test of step() on arrays
            stop = min(n, i + cfg.block_len - self._blk_len)
            seg, fseg = y[:, i:stop], forced[i:stop]
            yss = ys[:, i:stop] if ys is not None else None
            if self.state == "rest":
                ref = self.reference
                stat = _statistic(seg, ref.r_col, ref.a_col)
                if yss is not None:
                    hf = has_fill[i:stop]
                    if hf.any():
                        stat[hf] = _fill_statistic(seg[:, hf], ref.r_col, ref.s2_col, yss[:, hf])
                bad = stat > self._gamma
                bad |= fseg
                if bad.any():
                    j = int(np.argmax(bad))
                    self._append_array(seg[:, :j + 1], bool(fseg[:j + 1].any()),
                                       None if yss is None else yss[:, :j + 1])
                    idx = self.n + j
                    self.n = idx + 1
                    self._enter_motion()
                    out.append(Transition("motion", idx, idx))
                    if self._blk_len == cfg.block_len:
                        self._finish_block()  # cannot decide again: the settle ring is empty
                    i += j + 1
                    continue
            self._append_array(seg, bool(fseg.any()), yss)
            self.n += stop - i
            i = stop
            if self._blk_len == cfg.block_len:
                tr = self._finish_block()
                if tr is not None:
                    out.append(tr)
        return out

    def _append_array(self, seg: np.ndarray, forced: bool, ys: np.ndarray | None = None) -> None:
        if self._blk_rows:
            self._blk_arrays.append(np.asarray(self._blk_rows, dtype=np.int64).T)
            self._blk_rows = []
        self._blk_arrays.append(seg)
        self._blk_len += seg.shape[1]
        self._blk_forced = self._blk_forced or forced
        if ys is not None and ys.any():  # exact sums in Python integers (no int64 overflow)
            self._blk_fill = [b + sum(row) for b, row in zip(self._blk_fill, ys.tolist(), strict=True)]

    def _fill_run(self, fill_sd: np.ndarray | None, n: int) -> np.ndarray | None:
        """Y_sd (6, n) of a batch through the fill low-pass (None: zero throughout), keeping the
        count of samples until it is zero again as step() keeps it."""
        if fill_sd is None or not np.any(fill_sd):
            if not self._fill_left:
                return None
            q = np.zeros((6, n), dtype=np.int64)
        else:
            q = _quantize_sd(fill_sd)
        nz = np.flatnonzero(q.any(axis=0))
        if nz.size:
            self._fill_left = max(0, 2 * self.cfg.half_window - (n - 1 - int(nz[-1])))
        else:
            self._fill_left = max(0, self._fill_left - n)
        ys = self.fill_lowpass.run(q)
        return ys if ys.any() else None

    def _fast(self, y: np.ndarray, forced: np.ndarray, i: int, k: int,
              has_fill: np.ndarray | None = None) -> int | None:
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
            # a block with fills in its windows: the per-block path (their share in the tests)
            filled = None if has_fill is None else has_fill[i:i + k * b].reshape(k, b).any(axis=1)
            done = self._rest_fast(m, y3, f2, filled)
        else:
            done = self.acquisition.skip_many(y3, m.mean, m.var, m.var_line, f2.any(axis=1),
                                              self.n, self._resumed)
        self.n += done * b
        return done

    def _rest_fast(self, m: _ManyMoments, y3: np.ndarray, forced: np.ndarray,
                   filled: np.ndarray | None = None) -> int:
        """Rest: K blocks' reference updates at once (RestReference.update_many), each block
        tested against the reference in force during it. The first block that holds a sample
        above gamma, or whose block test might trigger (BlockTest.screen_many), is left to the
        per-block path; the parts are left in the state after the block before it."""
        com = self.reference.update_many(m.mean, m.var)
        r_blk, a_blk = com.r_blk, com.a_blk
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
        if filled is not None:
            event |= filled
        check = np.nonzero((bound > self._gamma) & ~event)[0]
        if check.size:
            stat = _block_statistic(y3[:, check], r_blk[check], a_blk[check])
            event[check] = (stat > self._gamma).any(axis=1)
        # block test at each block end, with the reference before that block's commit
        event |= self.block_test.screen_many(m.mean, com)
        done = int(np.argmax(event)) if event.any() else m.mean.shape[0]
        weights = self.reference.apply(com, done)
        if weights is not None:
            self.block_test.learn(weights)
        return done
