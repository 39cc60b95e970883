"""The streaming core shared by replay and the live service: IMU samples in, rests and fixes out.

Driven only by the IMU message clock; any split of the stream into batches gives the same events.
One Pipeline per IMU stream (the ingestion never mixes IMUs).

Flow per sample: drop non-finite and repeated-time samples; lost samples are filled
(companion.stream.gapfill); a longer gap is bridged, an outage at rest up to ``[detector] max_outage_s``
is bridged when the means before and after agree, anything else (or a backwards clock) ends the
run and the sample rate is measured again from the next RATE_SAMPLES samples; the stationarity
detector (companion.detect.stationarity) decides rest or motion;
samples of a rest, less the first and last ``edge_trim_s``, go into the segment statistics
(companion.solve.segment); after ``min_rest_s`` of used samples and then every ``update_interval_s`` a
refined fix (companion.solve.estimate) is emitted, and a final one when the rest ends.
"""

from __future__ import annotations

import copy
import dataclasses
import itertools
import math
from collections import deque
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from companion.detect.stationarity import DetectorConfig, StationarityDetector, Transition, chi2_isf
from companion.nav import Landmark
from companion.nav.constants import EARTH_RATE_RAD_S, STANDARD_GRAVITY_M_S2
from companion.nav.multiposition import MIN_TURN_RAD, MultiPosition, Position, solve_positions
from companion.nav.strapdown import ImuErrors, Motion, RestAttitude, integrate_motion
from companion.settings import PipelineSettings
from companion.solve.carry import Handover, HeldSighting, carry, not_used, rests_agree
from companion.solve.estimate import (
    StreamFacts,
    accel_bias_m_s2,
    estimate_fix,
    gyro_bias_rad_s,
    gyro_drift_rad_s,
    noise_density,
    rest_long_enough,
    scale_error,
)
from companion.solve.fix import Fix
from companion.solve.segment import (
    PiecewiseStats,
    SegmentStats,
    SegmentSummary,
    outage_statistic,
    side_by_side,
)
from companion.stream.fills import FillLedger, FillMark, variance_between
from companion.stream.gapfill import GapFiller
from companion.stream.turn import GyroIntegrator

RATE_SAMPLES = 17  # the sample period: the median of the first 16 intervals of a run, those of one period
SCALAR_BATCH_MAX = 48  # batches up to this size take the per-sample path (no numpy overhead)
LAZY_TRANSFER_ROWS = 512  # committed rows are handed to SegmentStats in chunks of this size
# An outage the rest survives: the chance that the means before and after, at rest, disagree by
# chance and end it anyway (per outage; a false alarm only starts a new rest). 1e-3 split 7 of 400
# simulated operations with outages (the second after an outage is one second of noise against a
# long mean, and its tail is heavier than the model's): a vehicle that moves turns or tilts by far
# more than chi-square(6) at 1e-6 lets through (0.1 deg of tilt is 17 mm/s^2 against ~0.02 of noise).
OUTAGE_FALSE_ALARM = 1e-6
ARMED_REPORTS_KEPT = 64  # arming reports remembered for the outage tests (live: one a second)
# Multi-position alignment (companion.nav.multiposition): the earlier rests of a run kept, and how
# old (IMU seconds between the rests' acquisitions) one may be: the gyro bias must not have moved.
MAX_POSITIONS = 4
MAX_POSITION_AGE_S = 3600.0
# Between two rests every sample is kept for the strapdown integration that carries sightings
# and joins rests (companion.solve.carry): at most this long a motion (120 s at 1 kHz: 6.7 MB). The
# two-position model takes one latitude for all and leaves out the transport rate, so rests are
# joined only within [estimate] max_carry_m of each other (100 m: 1.6e-5 rad of latitude).
MAX_CARRY_MOTION_S = 120.0


# Why a rest's sightings are not used at the next one, by how the rest ended (companion.solve.carry)
_ENDED = {
    "gap": "was sighted before the IMU stream stopped",
    "clock reset": "was sighted before the IMU clock restarted",
    "outage": "was sighted before an outage of the IMU stream after which the vehicle may have moved",
    "end of log": "was sighted before the end of the log",
}


def sorted_median(values: np.ndarray) -> float:
    """np.median's value (mean of the middle two for an even count) without np.median, whose
    first call imports numpy.ma: 15 ms of a replay's start-up."""
    v = np.sort(np.asarray(values, dtype=np.float64).reshape(-1))
    k = v.shape[0] // 2
    if v.shape[0] == 0:
        return math.nan
    return float(v[k]) if v.shape[0] % 2 else float((v[k - 1] + v[k]) / 2.0)


# ----------------------------------------------------------------------------- input


@dataclass(frozen=True, eq=False, slots=True)
class ImuBatch:
    """Consecutive samples of ONE IMU stream, FRD body frame, SI units.

    t_s: (N,) seconds on the IMU message's own clock (time_usec or time_boot_ms), increasing.
    omega_b_rad_s: (N, 3) angular rate; f_b_m_s2: (N, 3) specific force (about (0, 0, -g) level).
    message: the MAVLink message the samples came from (e.g. "HIGHRES_IMU").
    gyro_lsb_rad_s / accel_lsb_m_s2: field resolution; 0.0 for float fields, 1e-3 rad/s and
    9.80665e-3 m/s^2 for SCALED_IMU*/RAW_IMU, whose int16 values ArduPilot truncates toward zero.
    calibration_note: set by the ingestion when the Earth rate may have been calibrated away
    (ArduPilot boot gyro calibration with unknown offsets), in words; "" otherwise. It becomes
    one of the reasons a fix is not valid.
    autopilot: the sending autopilot's kind (companion.autopilot: "ardupilot", "px4", "" unknown),
    for the advice a fix's reason gives when the Earth rate is missing.
    The arrays are copied and made read-only. Any N >= 0 is fine. ``ImuBatch.adopt`` takes
    float64 arrays the caller hands over without a copy (the ingestion's fresh arrays).
    """

    t_s: np.ndarray
    omega_b_rad_s: np.ndarray
    f_b_m_s2: np.ndarray
    message: str = "HIGHRES_IMU"
    gyro_lsb_rad_s: float = 0.0
    accel_lsb_m_s2: float = 0.0
    calibration_note: str = ""
    autopilot: str = ""
    _adopted: bool = field(default=False, repr=False, compare=False, kw_only=True)

    @classmethod
    def adopt(cls, t_s: np.ndarray, omega_b_rad_s: np.ndarray, f_b_m_s2: np.ndarray,
              **kwargs) -> ImuBatch:
        """An ImuBatch that takes over the given arrays: float64 ones are not copied, so the
        caller must not write to them afterwards (they are made read-only)."""
        return cls(t_s, omega_b_rad_s, f_b_m_s2, _adopted=True, **kwargs)

    def __post_init__(self) -> None:
        # lean: the ingestion builds one of these per IMU message in the live service
        copy = None if self._adopted else True  # None: only when the dtype needs a conversion
        t = np.array(self.t_s, dtype=np.float64, copy=copy)
        w = np.array(self.omega_b_rad_s, dtype=np.float64, copy=copy)
        f = np.array(self.f_b_m_s2, dtype=np.float64, copy=copy)
        if t.ndim != 1:
            t = t.reshape(-1)
        n = t.shape[0]
        if w.shape != (n, 3) or f.shape != (n, 3):
            if n == 0 and w.size == 0 and f.size == 0:
                w, f = w.reshape(0, 3), f.reshape(0, 3)
            else:
                raise ValueError(f"ImuBatch needs t_s (N,), omega_b_rad_s (N, 3), f_b_m_s2 (N, 3); "
                                 f"got {t.shape}, {w.shape}, {f.shape}")
        lsb_g, lsb_a = self.gyro_lsb_rad_s, self.accel_lsb_m_s2
        if not (type(lsb_g) is float and type(lsb_a) is float and 0.0 <= lsb_g < math.inf
                and 0.0 <= lsb_a < math.inf):
            for name, v in (("gyro_lsb_rad_s", lsb_g), ("accel_lsb_m_s2", lsb_a)):
                if not (_is_number(v) and math.isfinite(v) and v >= 0):
                    raise ValueError(f"ImuBatch {name} must be finite and >= 0, got {v!r}")
            object.__setattr__(self, "gyro_lsb_rad_s", float(lsb_g))
            object.__setattr__(self, "accel_lsb_m_s2", float(lsb_a))
        if type(self.message) is not str or not self.message:
            raise ValueError(f"ImuBatch message must be a non-empty string, got {self.message!r}")
        note = self.calibration_note
        if type(note) is not str:
            if note is not None and not isinstance(note, str):
                raise ValueError(f"ImuBatch calibration_note must be a string, got {note!r}")
            object.__setattr__(self, "calibration_note", note or "")
        if type(self.autopilot) is not str:
            raise ValueError(f"ImuBatch autopilot must be a string, got {self.autopilot!r}")
        t.flags.writeable = False
        w.flags.writeable = False
        f.flags.writeable = False
        object.__setattr__(self, "t_s", t)
        object.__setattr__(self, "omega_b_rad_s", w)
        object.__setattr__(self, "f_b_m_s2", f)

    def __len__(self) -> int:
        return int(self.t_s.shape[0])


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


# ----------------------------------------------------------------------------- events

REST_STATES = frozenset({"collecting", "fixed"})  # the StateChanged states at rest


@dataclass(frozen=True)
class StateChanged:
    """The pipeline state became ``state`` at the sample with IMU time ``t_s``.

    States: "waiting" (start, or after a gap: not yet decided), "moving" (not at rest),
    "collecting" (at rest, not yet min_rest_s of data), "fixed" (at rest, a fix was emitted).
    """

    state: str
    t_s: float


@dataclass(frozen=True)
class MotionStarted:
    """A rest ended: ``t_s`` is the IMU time of the first moving sample (the one that decided)."""

    t_s: float


@dataclass(frozen=True)
class FixUpdate:
    """A fix of the current rest: interim (refined every update_interval_s) or final."""

    fix: Fix
    final: bool


@dataclass(frozen=True)
class SegmentEnded:
    """A rest segment closed. rest_*: detected rest (onset estimate .. end); used_*: samples used.

    cause: "motion", "gap", "clock reset" or "end of log".
    """

    rest_start_t_s: float
    rest_end_t_s: float
    used_start_t_s: float
    used_end_t_s: float
    samples_used: int
    cause: str


Event = StateChanged | MotionStarted | FixUpdate | SegmentEnded


@dataclass
class PipelineCounters:
    """Sample and event counts since the pipeline was created."""

    samples_in: int = 0
    samples_nonfinite: int = 0  # NaN or inf in time or data: dropped
    samples_duplicate_time: int = 0  # same time stamp as the previous sample: dropped
    samples_skipped: int = 0  # dropped while measuring the sample rate (a gap inside)
    samples_forced_motion: int = 0  # saturated int16 or beyond the clip limits: motion
    samples_filled: int = 0  # lost samples filled for the detector (companion.stream.gapfill)
    samples_used: int = 0  # entered a segment's statistics
    clock_gaps: int = 0  # gaps that ended the run: too long, or while not at rest
    clock_resets: int = 0  # the clock went backwards (autopilot reboot, log splice)
    gaps_bridged: int = 0  # lost samples (shorter than [detector] settle_s) bridged
    outages_bridged: int = 0  # longer stops at rest, bridged: the means before and after agree
    outages_ended_rest: int = 0  # stops after which the vehicle may have moved: a new rest
    segments: int = 0
    fixes: int = 0
    motion_events: int = 0

    def plus(self, other: PipelineCounters | None) -> PipelineCounters:
        """These counts and another pipeline's (of the same stream, an earlier boot) added."""
        if other is None:
            return dataclasses.replace(self)
        return PipelineCounters(*(getattr(self, f.name) + getattr(other, f.name)
                                  for f in dataclasses.fields(self)))


# ----------------------------------------------------------------------------- internals


class _Rows:
    """FIFO of samples: slices of read-only batch arrays, or rows (t, wx, wy, wz, fx, fy, fz).

    The array path pushes slices by reference (no copy); the per-sample path appends plain
    tuples to an open list (no numpy call per sample). Chunks are mutable lists:
    ["a", t, w, f, lo, hi, real] (real: None when every row arrived, else a bool array) or
    ["r", rows, lo] with rows (t, wx, wy, wz, fx, fy, fz, 1.0 if it arrived else 0.0). Rows that
    did not arrive are the gap filler's (companion.stream.gapfill).
    """

    __slots__ = ("_chunks", "first", "size")

    def __init__(self, first: int = 0):
        self._chunks: deque = deque()
        self.size = 0
        self.first = first  # index of the oldest row (run or rest index, as the owner counts)

    def push(self, t, w, f, lo: int, hi: int, real=None) -> None:
        if hi > lo:
            self._chunks.append(["a", t, w, f, lo, hi, real])
            self.size += hi - lo

    def push_row(self, row: tuple) -> None:
        chunks = self._chunks
        if chunks and chunks[-1][0] == "r":
            chunks[-1][1].append(row)
        else:
            chunks.append(["r", [row], 0])
        self.size += 1

    @staticmethod
    def _avail(c) -> int:
        return c[5] - c[4] if c[0] == "a" else len(c[1]) - c[2]

    @staticmethod
    def _advance(c, k: int) -> None:
        if c[0] == "a":
            c[4] += k
        else:
            c[2] += k
            if c[2] > 256 and 2 * c[2] > len(c[1]):  # release consumed rows of the open list
                del c[1][:c[2]]
                c[2] = 0

    def drop(self, k: int) -> None:
        k = min(k, self.size)
        self.size -= k
        self.first += k
        while k:
            c = self._chunks[0]
            avail = self._avail(c)
            if avail <= k:
                self._chunks.popleft()
                k -= avail
            else:
                self._advance(c, k)
                k = 0

    @staticmethod
    def _part(c, skip: int, take: int) -> tuple:
        """(t, w, f, real) of rows skip .. skip + take - 1 of chunk c (real None: all arrived)."""
        if c[0] == "a":
            lo = c[4] + skip
            real = c[6]
            return (c[1][lo:lo + take], c[2][lo:lo + take], c[3][lo:lo + take],
                    None if real is None else real[lo:lo + take])
        a = np.array(c[1][c[2] + skip:c[2] + skip + take], dtype=np.float64).reshape(-1, 8)
        real = a[:, 7] > 0.0
        return a[:, 0], a[:, 1:4], a[:, 4:7], None if real.all() else real

    @staticmethod
    def _join(parts: list) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
        if not parts:
            return np.empty(0), np.empty((0, 3)), np.empty((0, 3)), None
        if len(parts) == 1:
            return parts[0]
        xs = [side_by_side(p[1], p[2]) for p in parts]
        if all(x is not None for x in xs):  # one pass over 6 values a row, not two over 3
            t, x = np.concatenate([p[0] for p in parts]), np.concatenate(xs)
            w, f = x[:, :3], x[:, 3:]
        else:
            t, w, f = (np.concatenate([p[i] for p in parts]) for i in range(3))
        if all(p[3] is None for p in parts):
            return t, w, f, None
        real = np.concatenate([np.ones(p[0].shape[0], bool) if p[3] is None else p[3] for p in parts])
        return t, w, f, real

    def peek(self, skip: int, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
        """Rows skip .. skip + k - 1 (counted from the oldest held), as :meth:`pop` returns
        them; nothing removed."""
        parts = []
        for c in self._chunks:
            avail = self._avail(c)
            if skip >= avail:
                skip -= avail
                continue
            take = min(k, avail - skip)
            parts.append(self._part(c, skip, take))
            k -= take
            skip = 0
            if not k:
                break
        return self._join(parts)

    def pop(self, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
        """The k oldest rows as (t (k,), w (k, 3), f (k, 3), real) arrays, removed from the
        queue; real is None when every row arrived, else which did."""
        k = min(k, self.size)
        parts = []
        need = k
        while need:
            c = self._chunks[0]
            avail = self._avail(c)
            take = min(need, avail)
            parts.append(self._part(c, 0, take))
            if take == avail:
                self._chunks.popleft()
            else:
                self._advance(c, take)
            need -= take
        self.size -= k
        self.first += k
        return self._join(parts)

    def times(self) -> np.ndarray:
        parts = [c[1][c[4]:c[5]] if c[0] == "a" else np.array([r[0] for r in c[1][c[2]:]])
                 for c in self._chunks]
        return np.concatenate(parts) if parts else np.empty(0)

    def time_at(self, index: int) -> float:
        """Time of the row with index ``index`` (must be held)."""
        k = index - self.first
        for c in self._chunks:
            avail = self._avail(c)
            if k < avail:
                return float(c[1][c[4] + k]) if c[0] == "a" else c[1][c[2] + k][0]
            k -= avail
        raise IndexError(index)


class _Segment:
    __slots__ = ("armed", "armed_t", "base_thr", "breaks", "check", "configured", "fifo", "first_used",
                 "fixes", "followed_in", "handover", "held", "last_t", "lead", "n_rest", "next_thr",
                 "onset_t", "stats", "transferred", "turn_ref")

    def __init__(self, stats: PiecewiseStats, first_used: int, onset_t: float):
        self.stats = stats
        self.fifo = _Rows()
        self.first_used = first_used  # run index of the first row that may be used
        self.n_rest = 0  # rows pushed (after first_used)
        self.lead: tuple | None = None  # the rows from the onset to first_used (the start trim)
        self.transferred = 0  # rows handed to stats
        self.base_thr = math.inf  # time of the first fix: first used t + min_rest_s
        self.next_thr = math.inf
        self.armed: int | None = None  # rest index of the row whose commit triggers a fix
        self.armed_t = math.nan
        self.fixes = 0
        self.onset_t = onset_t
        self.last_t = math.nan  # newest row seen in this rest
        self.check: _OutageCheck | None = None  # an outage whose test is pending
        self.breaks: deque[int] = deque()  # rest indices where the stream stopped (gaps)
        # the sightings this rest may use, by name: taken here (add_sighting; the configured ones
        # at the first rest) or carried from earlier rests (companion.solve.carry)
        self.held: dict[str, HeldSighting] = {}
        self.followed_in = False  # the motion from the previous rest was followed, within max_carry_m
        self.configured = False  # the configured landmarks are held as sighted here
        self.handover: Handover | None = None  # the boot before's, until this rest's first fix tests it
        # integrated (s, attitude) and the fills' ledger (companion.stream.fills) at acquisition
        self.turn_ref: tuple[float, np.ndarray, FillMark] | None = None


class _Position(NamedTuple):
    """A finished rest kept for a multi-position alignment with the next ones of the run."""

    summary: SegmentSummary
    cov_omega_rad2_s2: np.ndarray  # the data's (no bias floor)
    turn_ref: tuple[float, np.ndarray, FillMark]
    onset_t_s: float  # the rest's first and last sample (IMU time)
    end_t_s: float
    followed_in: bool  # the motion from the rest before it was followed, within max_carry_m


class _OutageCheck:
    """An outage inside a rest, until the samples after it are in (Pipeline._gap)."""

    __slots__ = ("fills", "first", "pre", "state", "t_end_s", "t_start_s")

    def __init__(self, first: int, t_start_s: float, t_end_s: float, pre: SegmentSummary | None,
                 state: str):
        self.first = first  # rest index of the first row after the outage
        self.t_start_s = t_start_s  # last sample before it, first after it
        self.t_end_s = t_end_s
        self.pre = pre  # the segment's statistics before it (None: too short to test against)
        self.state = state  # the pipeline state before it, restored when the test passes
        self.fills: list[tuple[int, np.ndarray]] = []  # (row after `first`, the fill's 1-sigma)


class _Carry:
    """From the end of a rest to the next one: its sightings, where the motion starts, and every
    sample on the way (companion.solve.carry, companion.nav.strapdown). ``push``/``push_row`` as
    _Rows'; ``why_not`` says why the motion cannot be followed ("" while it can)."""

    __slots__ = ("errors", "held", "limit", "rows", "start", "why_not")

    def __init__(self, held: dict[str, HeldSighting], start: RestAttitude | None, errors: ImuErrors,
                 limit_rows: int, why_not: str = ""):
        self.held = held
        self.start = start
        self.errors = errors
        self.limit = limit_rows
        self.rows = _Rows()
        self.why_not = why_not

    def _check(self) -> None:
        if self.rows.size > self.limit:
            self.lose(f"was sighted before a motion of more than {MAX_CARRY_MOTION_S:g} s")

    def lose(self, why: str) -> None:
        if not self.why_not:
            self.why_not = why
        self.rows = _Rows()

    def push(self, t, w, f, lo: int, hi: int, real=None) -> None:
        if not self.why_not:
            self.rows.push(t, w, f, lo, hi, real)
            self._check()

    def push_row(self, row: tuple) -> None:
        if not self.why_not:
            self.rows.push_row(row)
            self._check()

    def motion(self) -> tuple[Motion | None, str]:
        """The strapdown integration of the samples (None and why not, when it cannot be done)."""
        if self.why_not:
            return None, self.why_not
        if self.start is None:
            return None, "was sighted at a rest whose attitude is unknown"
        t, w, f, real = self.rows.pop(self.rows.size)
        try:
            with np.errstate(all="ignore"):  # a reading beyond any sensor: NaN, not followed
                return integrate_motion(t, w, f, self.start, self.errors, real), ""
        except (ValueError, np.linalg.LinAlgError) as exc:
            return None, f"was sighted before a motion that could not be integrated ({exc})"


class _Run:
    """A stretch of the stream without gaps, at one measured sample rate."""

    def __init__(self, settings: PipelineSettings, rate_hz: float, gyro_lsb: float,
                 accel_lsb: float):
        s = settings
        self.rate_hz = rate_hz
        self.period_s = 1.0 / rate_hz
        cfg = DetectorConfig.for_rate(rate_hz, s.detector, gyro_lsb_rad_s=gyro_lsb,
                                      accel_lsb_m_s2=accel_lsb)
        self.detector = StationarityDetector(cfg)
        self.trim = round(s.detector.edge_trim_s * rate_hz)
        # rows kept while moving: enough to reach back from the acquisition to onset + trim
        self.hold = cfg.settle_blocks * cfg.block_len + 2 * cfg.half_window + 1
        self.taper = round(s.estimate.taper_s * rate_hz)
        self.block = max(4, round(s.estimate.batch_block_s * rate_hz))
        # outage test: [detector] settle_s of samples after it, chi-square(6) at OUTAGE_FALSE_ALARM
        self.check_rows = max(8, round(s.detector.settle_s * rate_hz))
        # motion inside that window: the rows the detector's low-pass reached back from it
        self.reach = 2 * cfg.half_window
        self.outage_threshold = chi2_isf(OUTAGE_FALSE_ALARM, 6)
        self.filler = GapFiller(self.period_s)
        self.n = 0  # rows given to the detector
        self.recent = _Rows()
        self.turn = GyroIntegrator()  # every row the detector sees: the turns between rests
        self.fills = FillLedger()  # and what the fills among those rows add to the turns
        self.positions: list[_Position] = []  # earlier rests of this run, for multi-position
        self.carry: _Carry | None = None  # since the last rest ended: the motion, for the next one
        self.seg: _Segment | None = None


def _rows_of(rows: list) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """GapFiller.push/flush rows as (t, x, real) arrays."""
    if not rows:
        return np.empty(0), np.empty((0, 6)), np.empty(0, bool)
    return (np.array([r[0] for r in rows]), np.array([r[1] for r in rows]),
            np.array([r[2] for r in rows], dtype=bool))


# ----------------------------------------------------------------------------- the pipeline


class Pipeline:
    """IMU batches in, events out. ``feed`` any batch sizes; ``finish`` at the end of a log."""

    def __init__(self, settings: PipelineSettings | None = None, *, configured_sightings: bool = True,
                 handover: Handover | None = None):
        """``configured_sightings``: the configured landmarks are sighted at this pipeline's first
        rest; False after an autopilot reboot. ``handover``: what the boot before held when it
        ended at rest (Pipeline.handover): used if this boot begins at rest and its first rest
        agrees with that one; else the fixes say why not."""
        self.settings = settings if settings is not None else PipelineSettings()
        self._configured_pending = configured_sightings
        self._handover = handover
        self._moved = False  # a motion decision since start (a handover needs none before its rest)
        # sightings that can no longer be used, by landmark name: the note every later fix carries
        # (those of the boot before provisionally, while a handover is pending)
        names = [lm.name for lm in self.settings.landmarks] if not configured_sightings else []
        names += list(handover.held) if handover is not None else []
        self._lost: dict[str, str] = {n: not_used(n, "was sighted before the autopilot rebooted")
                                      for n in dict.fromkeys(names)}
        self._counters = PipelineCounters()
        self._forced_done = 0  # forced-motion count of finished runs
        self._filled_done = 0  # and their filled samples
        self._state = "waiting"
        self._stream: tuple[str, float, float] | None = None
        self._note = ""
        self._autopilot = ""
        self._t_last: float | None = None  # newest sample through the detector
        self._t_in: float | None = None  # newest sample taken in (the gap filler may hold some)
        self._armed_times: list[float] = []  # IMU times of the latest arming reports
        self._pre = _Rows()
        self._run: _Run | None = None
        self.last_fix: Fix | None = None

    # ------------------------------------------------------------------ views

    @property
    def state(self) -> str:
        return self._state

    @property
    def counters(self) -> PipelineCounters:
        c = dataclasses.replace(self._counters)
        forced = self._forced_done
        if self._run is not None:
            forced += self._run.detector.forced_count
        c.samples_forced_motion = forced
        c.samples_filled = self._filled_done + (self._run.filler.filled if self._run else 0)
        return c

    @property
    def rate_hz(self) -> float:
        """Sample rate of the current run (nan before it was measured)."""
        return self._run.rate_hz if self._run is not None else math.nan

    @property
    def detector(self) -> StationarityDetector | None:
        return self._run.detector if self._run is not None else None

    # ------------------------------------------------------------------ input

    def feed(self, batch: ImuBatch) -> list[Event]:
        """Process one batch; returns the events it caused, in sample order."""
        if not isinstance(batch, ImuBatch):
            raise ValueError(f"feed() needs an ImuBatch, got {type(batch).__name__}")
        st = self._stream
        if st is None:
            self._stream = st = (batch.message, float(batch.gyro_lsb_rad_s),
                                 float(batch.accel_lsb_m_s2))
        elif (batch.message != st[0] or batch.gyro_lsb_rad_s != st[1]
              or batch.accel_lsb_m_s2 != st[2]):
            raise ValueError(f"one pipeline per IMU stream: got {batch.message} (LSB "
                             f"{batch.gyro_lsb_rad_s:g}, {batch.accel_lsb_m_s2:g}) after {st[0]} "
                             f"(LSB {st[1]:g}, {st[2]:g})")
        self._note = batch.calibration_note
        self._autopilot = batch.autopilot
        t = batch.t_s
        n = t.shape[0]
        self._counters.samples_in += n
        events: list[Event] = []
        if n == 0:
            return events
        w, f = batch.omega_b_rad_s, batch.f_b_m_s2
        if n == 1:
            self._one(t, w, f, 0, t.item(), w.tolist()[0], f.tolist()[0], events)
        elif n <= SCALAR_BATCH_MAX:
            for i, (ti, wi, fi) in enumerate(zip(t.tolist(), w.tolist(), f.tolist(), strict=True)):
                self._one(t, w, f, i, ti, wi, fi, events)
        else:
            self._many(t, w, f, events)
        return events

    def finish(self) -> list[Event]:
        """End of the log: close the open rest (final fix if long enough); state -> waiting."""
        events: list[Event] = []
        run = self._run
        if run is not None:
            self._merged(run, *_rows_of(run.filler.flush()), events)
            if run.seg is not None:
                self._close(run, "end of log", run.seg.last_t, events)
            self._forced_done += run.detector.forced_count
            self._filled_done += run.filler.filled
        self._run = None
        self._pre = _Rows()
        self._set_state("waiting", self._t_last if self._t_last is not None else math.nan, events)
        return events

    # ------------------------------------------------------------------ sample hygiene

    def _many(self, t, w, f, events) -> None:
        # a finite sum has no NaN or inf in it (both propagate): one pass in the usual case
        with np.errstate(over="ignore", invalid="ignore"):
            total = t + w[:, 0] + w[:, 1] + w[:, 2] + f[:, 0] + f[:, 1] + f[:, 2]
        if not np.isfinite(total).all():  # (huge finite values may overflow it: test each one)
            ok = np.isfinite(t) & np.isfinite(w).all(axis=1) & np.isfinite(f).all(axis=1)
            if not ok.all():
                self._counters.samples_nonfinite += int(t.shape[0] - np.count_nonzero(ok))
                t, w, f = t[ok], w[ok], f[ok]
        if t.shape[0] > 1 or (t.shape[0] == 1 and self._t_in is not None):
            prev = np.concatenate(([self._t_in if self._t_in is not None else -math.inf], t[:-1]))
            dup = t == prev
            if dup.any():
                self._counters.samples_duplicate_time += int(np.count_nonzero(dup))
                keep = ~dup
                t, w, f = t[keep], w[keep], f[keep]
        n, p = t.shape[0], 0
        while p < n:
            run = self._run
            if run is None:
                p = self._pre_push(t, w, f, p, n, events)
                continue
            x = side_by_side(w[p:], f[p:])  # the ingestion's rows as they are (read-only)
            if x is None:
                x = np.empty((n - p, 6))
                x[:, :3] = w[p:]
                x[:, 3:] = f[p:]
            tm, xm, real, taken, gap = run.filler.feed(t[p:], x)
            self._merged(run, tm, xm, real, events)
            p += taken
            if gap is not None and self._gap(run, float(t[p]), gap < 0, events):
                run.filler.resume()
        if n:
            self._t_in = float(t[-1])

    def _one(self, t, w, f, i: int, ti: float, wi, fi, events) -> None:
        """Sample i of a small batch (the live path); same effect as the array path."""
        s = ti + wi[0] + wi[1] + wi[2] + fi[0] + fi[1] + fi[2]
        if s - s != 0.0:  # NaN or inf anywhere (inf - inf is NaN)
            self._counters.samples_nonfinite += 1
            return
        if ti == self._t_in:
            self._counters.samples_duplicate_time += 1
            return
        self._t_in = ti
        run = self._run
        if run is None:
            self._pre_push(t, w, f, i, i + 1, events)
            return
        x = wi + fi
        filler = run.filler
        if filler.take_clean(ti, x):  # the usual case: nothing lost, nothing held
            self._one_row(run, ti, x, True, events)
            return
        rows, gap = filler.push(ti, np.array(x))
        for r in rows:
            self._one_row(run, r[0], r[1].tolist(), r[2], events)
        if gap is not None:
            if not self._gap(run, ti, gap < 0, events):
                self._pre_push(t, w, f, i, i + 1, events)
                return
            filler.resume()
            rows, _ = filler.push(ti, np.array(x))
            for r in rows:
                self._one_row(run, r[0], r[1].tolist(), r[2], events)

    def _one_row(self, run: _Run, ti: float, x: list[float], real: bool, events) -> None:
        """One sample out of the gap filler (real, or a fill for the detector only)."""
        w0, w1, w2, f0, f1, f2 = x
        self._t_last = ti
        idx = run.n
        run.n = idx + 1
        sd = None if real else run.filler.take_fill_sd(1)[0].tolist()
        tr = run.detector.step(w0, w1, w2, f0, f1, f2, sd)
        run.turn.push(ti, w0, w1, w2)
        run.fills.push(w0, w1, w2, real)
        row = (ti, w0, w1, w2, f0, f1, f2, 1.0 if real else 0.0)
        seg = run.seg
        if tr is None:
            if seg is None:
                rec = run.recent
                rec.push_row(row)
                if run.carry is not None:
                    run.carry.push_row(row)
                if rec.size > 2 * run.hold + 64:
                    rec.drop(rec.size - run.hold)
            elif idx >= seg.first_used and seg.n_rest and seg.check is None:  # the common case
                seg.fifo.push_row(row)
                nr = seg.n_rest = seg.n_rest + 1
                seg.last_t = ti
                if seg.armed is None and ti >= seg.next_thr:
                    seg.armed, seg.armed_t = nr - 1, ti
                while seg.armed is not None and seg.armed + run.trim + 1 <= seg.n_rest:
                    self._fire(run, seg, events)
                if seg.n_rest - run.trim - seg.transferred >= LAZY_TRANSFER_ROWS:
                    self._transfer(seg, seg.n_rest - run.trim)
            else:
                one = np.array([ti]), np.array([row[1:4]]), np.array([row[4:7]])
                self._rest_rows(run, *one, 0, 1, idx, events, None if real else np.zeros(1, bool),
                                None if real else np.array([sd]))
                self._check_outage(run, events)
            return
        self._transition(run, tr, ti, idx, lambda q: q.push_row(row), events)
        self._check_outage(run, events)

    def _merged(self, run: _Run, t, x, real, events) -> None:
        """Rows out of the gap filler (array path): the fills go on as rows flagged as such."""
        m = t.shape[0]
        if not m:
            return
        w, f = x[:, :3], x[:, 3:]
        flags = None if real.all() else real
        fill_sd = None
        if flags is not None:  # the fills' 1-sigma, for the detector (not data: their share)
            fill_sd = np.zeros((m, 6))
            fill_sd[~real] = run.filler.take_fill_sd(int(np.count_nonzero(~real)))
        q = 0
        while q < m:
            self._check_outage(run, events)
            limit = self._check_rows_left(run)  # a pending outage test decides on its window
            j = m if limit is None else min(m, q + max(1, limit))
            self._rows(run, t, w, f, q, j, events, flags, fill_sd)
            self._t_last = float(t[j - 1])
            q = j
        self._check_outage(run, events)

    def _gap(self, run: _Run, t_next: float, backwards: bool, events) -> bool:
        """The clock stepped back, or samples were lost for longer than the gap filler fills
        (companion.stream.gapfill.FILL_MAX_S), before t_next: bridge it (True) or end the run (False).

        The detector's low-pass starts afresh after it. A gap shorter than [detector] settle_s is
        bridged at once: motion that started in it is still there afterwards. A longer outage is
        bridged at rest only, up to [detector] max_outage_s, and the rest goes on only if the
        first [detector] settle_s after it agree with the rest before (segment.outage_statistic)
        and no arming was reported meanwhile.
        """
        s = self.settings.detector
        dt = t_next - self._t_last
        seg = run.seg
        if backwards or dt > s.max_outage_s or (dt > s.settle_s and seg is None):
            self._break(t_next, backwards, events)
            return False
        run.detector.resume()  # its low-pass must not join the two sides
        run.turn.resume()  # nothing is integrated across the gap: neither rotation nor time
        run.fills.resume()
        if seg is None:  # a turn in it was not seen: the rests before cannot be joined to the next
            run.positions = []
            if run.carry is not None:
                run.carry.lose(f"was sighted before a gap of {dt:.2g} s in the IMU stream while moving")
        if seg is not None:
            seg.breaks.append(seg.n_rest)  # nor may the statistics' tapers
            if seg.check is not None:
                # a gap inside the window of an outage test: decide on both, on a window that
                # starts afresh after it (a Hann mean across a gap does not cancel vibration:
                # 0.3-0.8 s gaps in the window put a tone-vibrated quiet gyro 870 and 3e5
                # chi-square units off)
                seg.check.t_end_s = t_next
                seg.check.first = seg.n_rest
                seg.check.fills = []
                if dt <= s.settle_s:
                    self._counters.gaps_bridged += 1
                return True
        if dt <= s.settle_s:
            self._counters.gaps_bridged += 1
            return True
        self._transfer(seg, max(seg.transferred, seg.n_rest - run.trim))
        pre = self._before_outage(run, seg)
        seg.check = _OutageCheck(seg.n_rest, self._t_last, t_next, pre, self._state)
        self._set_state("checking", t_next, events)
        return True

    def _before_outage(self, run: _Run, seg: _Segment) -> SegmentSummary | None:
        """What the samples after an outage are tested against: the rest's statistics, or for a
        rest younger than the test window plus the edge trims, its statistics with the rows
        of the trims added, the one before the outage and, if still too few, the one after the
        onset (the detector judged them at rest; a motion during the outage cannot reach back).
        None: too short to test against (the rest ends). Ending such young rests at every long
        gap made bursty loss start rests 4-8 s late."""
        if seg.stats.n >= run.check_rows:
            return seg.stats.summary()
        lead = 0 if seg.lead is None else seg.lead[0].shape[0]
        if seg.stats.n + seg.fifo.size + lead < run.check_rows:
            return None
        young = copy.deepcopy(seg.stats)
        if seg.stats.n + seg.fifo.size < run.check_rows and seg.transferred == 0:
            young.add(*seg.lead)  # oldest first: the start trim, then the rest's own rows
        young.add(*seg.fifo.peek(0, seg.fifo.size))
        return young.summary()

    def note_armed(self, imu_time_s: float) -> None:
        """The autopilot reported itself armed when the newest IMU sample taken in had time
        imu_time_s: the test of an outage that began at that sample fails (the vehicle may have
        moved), whichever of the heartbeat and the samples after the outage is processed first."""
        times = self._armed_times
        times.append(imu_time_s)
        if len(times) > ARMED_REPORTS_KEPT:
            del times[:-ARMED_REPORTS_KEPT]

    def _check_rows_left(self, run: _Run) -> int | None:
        seg = run.seg
        if seg is None or seg.check is None:
            return None
        return max(0, run.check_rows - (seg.n_rest - seg.check.first))

    def _check_outage(self, run: _Run, events) -> None:
        """Decide a pending outage test once its window of samples after the outage is in."""
        seg = run.seg
        if seg is None or seg.check is None or self._check_rows_left(run):
            return
        check = seg.check
        seg.check = None
        if self._outage_agrees(run, seg, check, run.check_rows):
            self._counters.outages_bridged += 1
            self._set_state(check.state, check.t_end_s, events)
            self._settle_rows(run, seg, events)
            return
        # the vehicle may have moved: the rest ended when the stream stopped
        self._counters.outages_ended_rest += 1
        seg.n_rest = check.first
        self._close(run, "outage", check.t_start_s, events)
        run.detector.restart()
        run.recent = _Rows(first=run.n)
        self._set_state("moving", check.t_end_s, events)

    def _outage_agrees(self, run: _Run, seg: _Segment, check: _OutageCheck, rows: int) -> bool:
        """The first ``rows`` rows after the outage agree with the rest before it
        (segment.outage_statistic at most the threshold) and no arming was reported in it."""
        armed = any(check.t_start_s <= t <= check.t_end_s for t in self._armed_times)
        if check.pre is None or armed:
            return False
        _, ww, ff, _ = seg.fifo.peek(check.first - seg.transferred, rows)
        sd = None
        if check.fills:
            sd = np.zeros((ww.shape[0], 6))
            for at, row in check.fills:
                if at < sd.shape[0]:
                    sd[at] = row
        return outage_statistic(check.pre, ww, ff, sd) <= run.outage_threshold

    def _break(self, t_next: float, backwards: bool, events) -> None:
        """A gap or a backwards clock before the sample at t_next: the run ends."""
        run = self._run
        if backwards:
            self._counters.clock_resets += 1
        else:
            self._counters.clock_gaps += 1
        if run is not None:
            if run.seg is not None:
                self._close(run, "clock reset" if backwards else "gap", run.seg.last_t, events)
            if run.carry is not None:
                self._lose(run.carry.held, "was sighted before the IMU stream stopped while moving")
            self._forced_done += run.detector.forced_count
            self._filled_done += run.filler.filled
        self._run = None
        self._pre = _Rows()
        self._t_last = None  # the next sample starts afresh (do not count the reset twice)
        self._t_in = None
        self._set_state("waiting", t_next, events)

    def _pre_push(self, t, w, f, p: int, n: int, events) -> int:
        """Collect the first RATE_SAMPLES rows of a run, measure the rate, start the run."""
        i = p
        while i < n:
            if self._t_last is not None and t[i] < self._t_last:
                self._counters.clock_resets += 1
                self._counters.samples_skipped += self._pre.size
                self._pre = _Rows()
            need = RATE_SAMPLES - self._pre.size
            stop = min(n, i + need)
            back = np.nonzero(np.diff(t[i:stop]) < 0.0)[0]
            if back.size:
                stop = i + int(back[0]) + 1
            self._pre.push(t, w, f, i, stop)
            self._t_last = self._t_in = float(t[stop - 1])
            i = stop
            if self._pre.size < RATE_SAMPLES:
                continue
            ts = self._pre.times()
            d = np.diff(ts)
            # intervals of one period: lost samples make longer ones (multiples), and at 20 % loss
            # 8 of 16 intervals are longer 1 run in 140: the plain median then made 200 Hz 100 Hz.
            # Those within 1.5x the lower quartile (3 odd short intervals do not move it)
            period = sorted_median(d[d <= 1.5 * np.sort(d)[d.shape[0] // 4]])
            gaps = np.nonzero(d > self.settings.estimate.max_gap_periods * period)[0]
            if gaps.size:
                g = int(gaps[-1]) + 1
                self._counters.clock_gaps += 1
                self._counters.samples_skipped += g
                self._pre.drop(g)
                continue
            facts = self._stream
            run = _Run(self.settings, 1.0 / period, facts[1], facts[2])
            self._run = run
            tt, ww, ff, _ = self._pre.pop(self._pre.size)
            self._pre = _Rows()
            tm, xm, real, _, _ = run.filler.feed(tt, np.concatenate([ww, ff], axis=1))
            self._merged(run, tm, xm, real, events)
            return i
        return i

    # ------------------------------------------------------------------ routing

    def _rows(self, run: _Run, t, w, f, p: int, j: int, events, real=None, fill_sd=None) -> None:
        """Rows p..j-1 of a gap-free stretch of the current run (array path); ``real``: which
        rows arrived (None: all), the others are the gap filler's, with the 1-sigma ``fill_sd``
        of their errors."""
        base = run.n
        transitions = run.detector.process(w[p:j], f[p:j],
                                           None if fill_sd is None else fill_sd[p:j])
        run.n = base + (j - p)
        pos = p
        turned = p  # rows given to the turn integrator: up to each transition first
        for tr in transitions:
            k = p + (tr.index - base)
            run.turn.feed(t[turned:k + 1], w[turned:k + 1])
            run.fills.feed(w[turned:k + 1], None if real is None else real[turned:k + 1])
            turned = k + 1
            if tr.kind == "motion":
                if k > pos:
                    self._rest_rows(run, t, w, f, pos, k, base + (pos - p), events, real, fill_sd)
            elif k + 1 > pos:
                self._moving_rows(run, t, w, f, pos, k + 1, real)
            self._transition(run, tr, float(t[k]), tr.index,
                             lambda q, k=k: q.push(t, w, f, k, k + 1, real), events, routed=True)
            pos = k + 1
        run.turn.feed(t[turned:j], w[turned:j])
        run.fills.feed(w[turned:j], None if real is None else real[turned:j])
        if j > pos:
            if run.seg is not None:
                self._rest_rows(run, t, w, f, pos, j, base + (pos - p), events, real, fill_sd)
            else:
                self._moving_rows(run, t, w, f, pos, j, real)

    def _transition(self, run: _Run, tr: Transition, tk: float, idx: int, push_current, events,
                    routed: bool = False) -> None:
        """Act on a detector decision at the sample with time tk and run index idx.

        ``push_current(queue)`` puts that sample into a _Rows; ``routed``: it is already in
        run.recent (array path).
        """
        if tr.kind in ("motion", "moving"):
            self._moved = True
        if tr.kind == "motion":
            self._counters.motion_events += 1
            events.append(MotionStarted(tk))
            self._set_state("moving", tk, events)
            if run.seg is not None:
                self._close(run, "motion", tk, events)
            run.recent = _Rows(first=idx)
            push_current(run.recent)
            if run.carry is not None:
                push_current(run.carry)
            return
        if not routed:
            push_current(run.recent)
            if run.carry is not None:
                push_current(run.carry)
        if tr.kind == "moving":
            self._set_state("moving", tk, events)
            return
        # rest acquired: the rest began at onset; use rows from onset + trim on
        recent = run.recent
        onset_t = recent.time_at(max(tr.onset_index, recent.first))
        stats = PiecewiseStats(lambda: SegmentStats(run.taper, run.block,
                                                    sample_period_s=run.period_s,
                                                    max_blocks=self.settings.estimate.batch_max_blocks))
        seg = _Segment(stats, tr.onset_index + run.trim, onset_t)
        seg.turn_ref = (*run.turn.reference(), run.fills.mark())
        self._arrive(run, seg)
        run.seg = seg
        run.recent = _Rows()
        self._set_state("collecting", tk, events)
        if recent.first < seg.first_used:
            skip = max(0, tr.onset_index - recent.first)
            if skip < seg.first_used - recent.first:  # kept for an outage early in the rest
                seg.lead = recent.peek(skip, seg.first_used - recent.first - skip)
            recent.drop(seg.first_used - recent.first)
        if recent.size:
            r0 = recent.first
            tt, ww, ff, real = recent.pop(recent.size)
            self._rest_rows(run, tt, ww, ff, 0, tt.shape[0], r0, events, real)

    def _moving_rows(self, run: _Run, t, w, f, lo: int, hi: int, real=None) -> None:
        rec = run.recent
        rec.push(t, w, f, lo, hi, real)
        if run.carry is not None:
            run.carry.push(t, w, f, lo, hi, real)
        if rec.size > 2 * run.hold + 64:
            rec.drop(rec.size - run.hold)

    def _rest_rows(self, run: _Run, t, w, f, lo: int, hi: int, r0: int, events, real=None,
                   fill_sd=None) -> None:
        """Rows lo..hi-1 (run indices from r0) belong to the open rest; ``fill_sd``: the 1-sigma
        of the fills among them (rows of 0 where a sample arrived; None: all arrived)."""
        seg = run.seg
        if r0 < seg.first_used:
            skip = min(hi - lo, seg.first_used - r0)
            lo += skip
            r0 += skip
        if lo >= hi:
            if hi > 0:
                seg.last_t = float(t[hi - 1])
            return
        if seg.n_rest == 0:
            seg.base_thr = float(t[lo]) + self.settings.estimate.min_rest_s
            seg.next_thr = seg.base_thr
        first_rest = seg.n_rest
        check = seg.check
        if check is not None and fill_sd is not None:  # fills in an outage test's window
            for k in np.flatnonzero(fill_sd[lo:hi].any(axis=1)).tolist():
                at = first_rest + k - check.first
                if 0 <= at < run.check_rows:
                    check.fills.append((at, fill_sd[lo + k]))
        seg.fifo.push(t, w, f, lo, hi, real)
        seg.n_rest += hi - lo
        seg.last_t = float(t[hi - 1])
        if seg.armed is None:
            if hi - lo == 1:
                if t[lo] >= seg.next_thr:
                    seg.armed, seg.armed_t = first_rest, float(t[lo])
            else:
                k = int(np.searchsorted(t[lo:hi], seg.next_thr, side="left"))
                if k < hi - lo:
                    seg.armed, seg.armed_t = first_rest + k, float(t[lo + k])
        self._settle_rows(run, seg, events)

    def _settle_rows(self, run: _Run, seg: _Segment, events) -> None:
        """Fixes that are due, and rows older than the trim handed to the statistics; both wait
        while an outage test is pending (the rows after the outage are not yet known good)."""
        if seg.check is not None:
            return
        trim = run.trim
        while seg.armed is not None and seg.armed + trim + 1 <= seg.n_rest:
            self._fire(run, seg, events)
        if seg.n_rest - trim - seg.transferred >= LAZY_TRANSFER_ROWS:
            self._transfer(seg, seg.n_rest - trim)

    def _transfer(self, seg: _Segment, upto: int) -> None:
        """Rows of the rest up to index upto into the statistics, a new piece at each gap."""
        while seg.breaks and seg.breaks[0] <= upto:
            self._transfer_rows(seg, seg.breaks.popleft())
            seg.stats.split()
        self._transfer_rows(seg, upto)

    def _transfer_rows(self, seg: _Segment, upto: int) -> None:
        k = upto - seg.transferred
        if k <= 0:
            return
        tt, ww, ff, real = seg.fifo.pop(k)
        seg.stats.add(tt, ww, ff, real)
        seg.transferred = upto
        self._counters.samples_used += k if real is None else int(np.count_nonzero(real))

    def _fire(self, run: _Run, seg: _Segment, events) -> None:
        """The armed row is now older than the trim: emit an interim fix as of that row."""
        armed = seg.armed
        t_now = seg.fifo.time_at(armed + run.trim)  # the newest row: the one that committed it
        self._transfer(seg, armed + 1)
        self._emit_fix(run, seg, False, events)
        if self._state != "fixed":
            self._set_state("fixed", t_now, events)
        interval = self.settings.estimate.update_interval_s
        if math.isinf(interval):
            seg.next_thr = math.inf
        else:
            k = math.floor((seg.armed_t - seg.base_thr) / interval) + 1
            seg.next_thr = seg.base_thr + k * interval
            while seg.next_thr <= seg.armed_t:  # round-off guard
                k += 1
                seg.next_thr = seg.base_thr + k * interval
        seg.armed = None
        if seg.fifo.size:
            ts = seg.fifo.times()
            j = int(np.searchsorted(ts, seg.next_thr, side="left"))
            if j < ts.shape[0]:
                seg.armed, seg.armed_t = seg.transferred + j, float(ts[j])

    def _position(self, summary: SegmentSummary, seg: _Segment, end_t_s: float) -> _Position:
        """A rest for the alignment: its data covariance (no bias floor: the alignment estimates
        the bias), the int16 truncation of the field included as the estimator takes it."""
        lsb2 = self._stream[1] ** 2 / 3.0
        return _Position(summary, summary.cov_omega_rad2_s2 + lsb2 * np.eye(3), seg.turn_ref, seg.onset_t,
                         end_t_s, seg.followed_in)

    def _alignment(self, run: _Run, seg: _Segment, summary: SegmentSummary) -> MultiPosition | None:
        """The earlier rests of this run joined to this one (companion.nav.multiposition), when one
        of them is at least MIN_TURN_RAD away in heading, as the gyro measured the turn; else None."""
        if not run.positions or seg.turn_ref is None or not self.settings.estimate.multi_position:
            return None
        bias = gyro_bias_rad_s(self.settings)
        if not bias < EARTH_RATE_RAD_S:  # a gyro that sees no Earth rate through its bias: nothing to join
            return None
        t_ref, c_ref, _ = seg.turn_ref
        recent: list[_Position] = []  # the rests before this one, each reached from the one before
        followed = seg.followed_in  # by a motion followed, within max_carry_m (companion.solve.carry)
        for q in reversed(run.positions):
            if not followed or t_ref - q.turn_ref[0] > MAX_POSITION_AGE_S:
                break
            recent.insert(0, q)
            followed = q.followed_in
        if not recent:
            return None
        rests = [*recent, self._position(summary, seg, math.inf)]
        turns = [abs(math.atan2(r[1, 0], r[0, 0])) for r in (q.turn_ref[1].T @ c_ref for q in recent)]
        if max(turns) < MIN_TURN_RAD:
            return None
        first = rests[0]
        positions = [Position(first.summary.omega_b_rad_s, first.summary.f_b_m_s2, first.cov_omega_rad2_s2)]
        for prev, cur in itertools.pairwise(rests):  # each with the rotation measured since the last
            rotation = prev.turn_ref[1].T @ cur.turn_ref[1]
            dt = cur.turn_ref[0] - prev.turn_ref[0]
            # the gyro's white noise over dt, and what the fills among the samples got wrong
            noise = (max(noise_density(prev.summary), noise_density(cur.summary)) * dt
                     + variance_between(prev.turn_ref[2], cur.turn_ref[2], run.period_s))
            if not math.isfinite(noise):
                return None
            positions.append(Position(cur.summary.omega_b_rad_s, cur.summary.f_b_m_s2, cur.cov_omega_rad2_s2,
                                      rotation, dt, noise))
        try:
            return solve_positions(positions, bias, lat_method=self.settings.estimate.lat_method,
                                   drift_sigma_rad_s=gyro_drift_rad_s(self.settings),
                                   turn_scale_error=scale_error(self.settings.gyro_scale_ppm),
                                   level_sigma_rad=accel_bias_m_s2(self.settings) / STANDARD_GRAVITY_M_S2)
        except (ValueError, np.linalg.LinAlgError):
            return None

    def add_sighting(self, landmark: Landmark) -> tuple[list[Event], str | None]:
        """A landmark sighted during the current rest (its bearing relative to this rest's heading):
        it joins the configured landmarks (replacing one of the same name) for every fix of this
        rest, and the fix is solved again at once with the data so far. Returns (events, None),
        or ([], why not) when there is no rest to apply it to."""
        run = self._run
        seg = run.seg if run is not None else None
        if seg is None or self._state not in ("collecting", "fixed"):
            return [], (f"the vehicle is not at rest (state {self._state}): a bearing needs the heading "
                        "of a rest")
        seg.held[landmark.name] = HeldSighting(landmark)
        self._lost.pop(landmark.name, None)
        events: list[Event] = []
        if self._state == "fixed":
            self._transfer(seg, max(seg.transferred, seg.n_rest - run.trim))
            self._emit_fix(run, seg, False, events)
        return events, None

    def _facts(self, run: _Run) -> StreamFacts:
        return StreamFacts(self._stream[0], run.rate_hz, self._stream[1], self._stream[2], self._note,
                           self._autopilot)

    def _emit_fix(self, run: _Run, seg: _Segment, final: bool, events) -> None:
        summary = seg.stats.summary()
        if seg.handover is not None:
            h, seg.handover = seg.handover, None
            if rests_agree(h.pre, summary, run.outage_threshold):
                seg.held = h.held | seg.held
                for name in h.held:
                    self._lost.pop(name, None)
            else:
                self._lose(h.held, "was sighted before the autopilot rebooted, and the rest after it does "
                                   "not agree with the rest before (the vehicle moved)")
        facts = self._facts(run)
        sharing = sum(h.carried for h in seg.held.values())  # their turn errors are one (carry.py)
        settings = dataclasses.replace(self.settings,
                                       landmarks=tuple(h.effective(sharing) for h in seg.held.values()))
        fix = estimate_fix(summary, settings, facts, alignment=self._alignment(run, seg, summary),
                           carried=seg.held, not_used=tuple(self._lost.values()))
        if seg.configured:
            self._configured_pending = False
        seg.fixes += 1
        self._counters.fixes += 1
        self.last_fix = fix
        events.append(FixUpdate(fix, final))

    # ------------------------------------------------------------------ sightings between rests

    def handover(self) -> Handover | None:
        """What the next boot may keep, taken before finish() when the autopilot rebooted: the
        sightings of the rest the stream ended in, if it ended at rest (None otherwise)."""
        run = self._run
        seg = run.seg if run is not None else None
        if seg is None or seg.check is not None or self._state not in ("collecting", "fixed"):
            return None
        if seg.stats.n < 2 or not seg.held:
            return None
        held = self._own_sightings(seg)
        return Handover(held, seg.stats.summary()) if held else None

    def _own_sightings(self, seg: _Segment) -> dict[str, HeldSighting]:
        """The sightings a rest passes on: a stop too short for a fix is not the configured
        landmarks' rest (they wait for the next one), its own live ones go on."""
        if not (seg.configured and not seg.fixes):
            return dict(seg.held)
        configured = set(self.settings.landmarks)
        return {n: h for n, h in seg.held.items() if h.landmark not in configured}

    def _lose(self, held: dict[str, HeldSighting], why: str) -> None:
        for name in held:
            self._lost[name] = not_used(name, why)

    def _arrive(self, run: _Run, seg: _Segment) -> None:
        """A rest was acquired: the sightings it may use (the configured ones at the first rest,
        else those carried through the motion since the last) and whether that motion was followed."""
        if self._handover is not None:  # the first rest after a reboot: still where it was?
            h, self._handover = self._handover, None
            if self._moved:
                self._lose(h.held, "was sighted before the autopilot rebooted, and the vehicle moved since")
            else:
                seg.handover = h  # tested on this rest's first fix
        if self._configured_pending:  # until a rest lasts min_rest_s (a fix): short stops do not count
            seg.held = {lm.name: HeldSighting(lm) for lm in self.settings.landmarks}
            seg.configured = True
            for name in seg.held:
                self._lost.pop(name, None)
        c, run.carry = run.carry, None
        if c is None:
            return
        motion, why = c.motion()
        max_carry_m = self.settings.estimate.max_carry_m
        kept, lost = carry(c.held, motion, why, max_carry_m)
        seg.held = kept | seg.held
        self._lost.update(lost)
        seg.followed_in = motion is not None and motion.followed and motion.distance_m <= max_carry_m

    def _departure(self, run: _Run, seg: _Segment, pending_outage: bool) -> _Carry:
        """A rest ended with motion: what the next rest needs to follow it (the rest's attitude,
        the sensor errors, its last samples, which were not used: the motion may begin in them)."""
        limit = int(MAX_CARRY_MOTION_S * run.rate_hz)
        if seg.stats.n < 2:
            return _Carry(seg.held, None, ImuErrors(0.0, 0.0, 0.0, 0.0, 0.0, 0.0), limit,
                          "was sighted at a rest too short to level")
        summary = seg.stats.summary()
        s = self.settings
        t_rest = max(summary.duration_s, run.period_s)
        errors = ImuErrors(gyro_bias_rad_s(s), accel_bias_m_s2(s), scale_error(s.gyro_scale_ppm),
                           scale_error(s.accel_scale_ppm),
                           float(np.trace(summary.cov_omega_rad2_s2)) / 3.0 * t_rest,
                           float(np.trace(summary.cov_f_m2_s4)) / 3.0 * t_rest)
        if pending_outage:
            return _Carry(seg.held, None, errors, limit, _ENDED["outage"])
        fix = self.last_fix if seg.fixes else estimate_fix(
            summary, dataclasses.replace(s, landmarks=()), self._facts(run))
        deg = (fix.lat_deg, fix.roll_deg, fix.pitch_deg, fix.heading_deg)
        start = None
        if all(math.isfinite(x) for x in deg):
            start = RestAttitude(*(math.radians(x) for x in deg), math.radians(fix.sigma_heading_deg),
                                 float(np.linalg.norm(summary.f_b_m_s2)))
        c = _Carry(seg.held, start, errors, limit)
        if seg.fifo.size:
            tt, ww, ff, real = seg.fifo.pop(seg.fifo.size)
            c.push(tt, ww, ff, 0, tt.shape[0], real)
        return c

    def _close(self, run: _Run, cause: str, end_t: float, events) -> None:
        seg = run.seg
        run.seg = None
        if seg.check is not None and cause == "motion":
            # motion inside an outage test's window: the rows before it that the detector's
            # low-pass did not reach from the motion, if at least half the window, are the test
            # (ending the rest at the outage's start cut a rest 3.6 s short when a turn began
            # 0.8 s after a 2.8 s outage: seed 411 of tests/helpers_operation.py)
            rows = seg.n_rest - run.reach - seg.check.first
            if rows >= max(8, run.check_rows // 2) and self._outage_agrees(run, seg, seg.check, rows):
                self._counters.outages_bridged += 1
                seg.check = None
        pending = seg.check is not None
        if seg.check is not None:  # ended before its outage test: nothing after the outage counts
            seg.n_rest = seg.check.first
            end_t = min(end_t, seg.check.t_start_s)
        self._transfer(seg, max(seg.transferred, seg.n_rest - run.trim))
        stats = seg.stats
        if stats.n >= 2 and rest_long_enough(stats.t_last_s - stats.t_first_s,
                                             self.settings.estimate.min_rest_s):
            self._emit_fix(run, seg, True, events)
            if seg.turn_ref is not None and cause == "motion":  # a rest the next ones can turn from
                kept = [*run.positions, self._position(stats.summary(), seg, end_t)]
                run.positions = kept[-MAX_POSITIONS:]
        seg.held = self._own_sightings(seg)
        if cause == "motion":  # the motion that begins here is followed to the next rest
            run.carry = self._departure(run, seg, pending)
        else:
            self._lose(seg.held, _ENDED[cause])
        self._counters.segments += 1
        events.append(SegmentEnded(seg.onset_t, end_t, stats.t_first_s, stats.t_last_s, stats.n_real,
                                   cause))  # the samples that arrived, as Fix.samples counts them

    def _set_state(self, state: str, t_s: float, events) -> None:
        if state != self._state:
            self._state = state
            events.append(StateChanged(state, t_s))
