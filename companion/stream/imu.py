"""IMU ingestion: MAVLink IMU messages (decoded by companion.wire) into SI samples on their own clock.

One stream per (message, system, component, IMU id): streams are never mixed. Each stream's clock
is put in order by companion.stream.clock (reorder window, repeats, wild stamps, wraps, reboots, all
counted). What the autopilot did to the gyro is read from PARAM_VALUE (companion.autopilot):
ArduPilot's boot gyro calibration is undone when its offsets are known; PX4's EKF2 bias
subtraction cannot be, and is said (docs/autopilots.md).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable
from typing import NamedTuple

import numpy as np

from companion import autopilot
from companion.autopilot import offset_param_names
from companion.nav.constants import STANDARD_GRAVITY_M_S2
from companion.pipeline import ImuBatch
from companion.stream.clock import ClockCounters, StreamClock
from companion.stream.kernel import KERNEL
from companion.wire.heartbeat import is_autopilot

# Best first: float before int16 (1 mrad/s is 14x the Earth rate), then ArduPilot's IMU0 streams.
IMU_PRIORITY = ("HIGHRES_IMU", "SCALED_IMU", "RAW_IMU", "SCALED_IMU2", "SCALED_IMU3")
IMU_NAMES = frozenset(IMU_PRIORITY)
MILLI_G_M_S2 = STANDARD_GRAVITY_M_S2 * 1e-3
# Samples held back waiting for INS_GYR_CAL / INS_GYROFFS_* before going on without them.
PARAM_WAIT_S = 30.0
NO_CALIBRATION = "INS_GYR_CAL=0: no boot gyro calibration"
# HIGHRES_IMU fields_updated bits 0-5: xacc yacc zacc xgyro ygyro zgyro (common.xml).
HIGHRES_IMU_BITS = 0x3F


@dataclasses.dataclass(frozen=True, order=True)
class StreamKey:
    """Which IMU a sample came from; ``rank`` orders streams best first."""

    rank: int
    message: str
    sysid: int
    compid: int
    imu_id: int

    def label(self) -> str:
        extra = f" id {self.imu_id}" if self.message in ("HIGHRES_IMU", "RAW_IMU") and self.imu_id else ""
        return f"{self.message}{extra} from system {self.sysid}/{self.compid}"


def _imu_index(message: str, imu_id: int) -> int:
    """ArduPilot's IMU instance behind a stream: RAW_IMU/SCALED_IMU are IMU0, SCALED_IMU2/3 IMU1/2."""
    return {"SCALED_IMU2": 1, "SCALED_IMU3": 2}.get(message, imu_id)


class GyroCal(NamedTuple):
    """What the autopilot did to a stream's gyro (ImuIngest.gyro_calibration)."""

    decided: bool  # the parameters that tell have all been seen
    offsets: np.ndarray | None  # boot offsets to add back (ArduPilot), rad/s
    note: str  # in words, for the replay summary and, when removed, the fix's reasons
    removed: bool  # the Earth rate is known to be gone from this stream


class _Stream:
    """Clock and calibration state of one IMU stream."""

    def __init__(self, key: StreamKey) -> None:
        self.key = key
        self.clock: StreamClock | None = None  # created with the first sample (us or ms)
        self.next_seq = 0  # arrival number of the next sample
        self.held_cols: _Cols | None = None  # samples the clock still holds, from held_seq0 on
        self.held_seq0 = 0
        self.counters = ClockCounters()
        self.samples = 0
        self.held: list[tuple[int, np.ndarray, np.ndarray, np.ndarray]] = []  # (epoch, t_s, w, f) runs
        self.held_span_s = 0.0
        self.released = False
        self.cal_epoch = 0  # the clock epoch (boot) the calibration decision is for
        self.cal_since_pos = -1  # offsets must have arrived after this byte position
        self.cal_until_pos: int | None = None  # and before this one (the next boot), once known
        self.note = ""
        self.earth_rate_removed = False  # boot calibration known to have removed it, not undone
        self.offsets_rad_s: np.ndarray | None = None
        # per clock epoch, sparse (t_s, log_usec) pairs, one a second (epochs reuse IMU times)
        self.log_map: dict[int, list[tuple[float, int]]] = {}


class ImuIngest:
    """Turns wire batches into ImuBatch per stream. ``feed`` returns (key, epoch, batch) triples.

    A new epoch (the autopilot rebooted) must start a new pipeline: its clock restarted.
    """

    def __init__(self, *, system_id: int | None = None, add_back_offsets: bool = True) -> None:
        self.system_id = system_id
        # IMU messages of other autopilots, left out: (message, system id) -> count
        self.other_systems: dict[tuple[str, int], int] = {}
        self.add_back_offsets = add_back_offsets
        self.streams: dict[StreamKey, _Stream] = {}
        # (sysid, name) -> every (value, byte position it arrived at), in arrival order: offsets
        # belong to the boot they arrived in, since ArduPilot calibrates again at every boot (and
        # one chunk may hold the end of a boot, the reboot and the next boot's offsets).
        self.params: dict[tuple[int, str], list[tuple[float, int]]] = {}
        self.autopilots: dict[int, str] = {}  # sysid -> companion.autopilot kind, from HEARTBEAT

    # -- parameters ---------------------------------------------------------------------------
    def _take_heartbeats(self, hb: np.ndarray) -> None:
        """Which autopilot each system is (its first autopilot HEARTBEAT), for the parameter rules."""
        for sysid, ap, mav_type in zip(*(hb[c].tolist() for c in ("_sysid", "autopilot", "type")),
                                       strict=True):
            if sysid not in self.autopilots and is_autopilot(ap, mav_type):
                self.autopilots[sysid] = autopilot.kind_of(ap)

    def _take_params(self, pv: np.ndarray) -> None:
        names = [pid.split(b"\0", 1)[0].decode("ascii", "replace") for pid in pv["param_id"].tolist()]
        values = pv["param_value"].astype(np.float64)
        if autopilot.EKF2_IMU_CTRL in names:  # a PX4 parameter: integers come bytewise
            values = np.where(np.array(names) == autopilot.EKF2_IMU_CTRL,
                              autopilot.bytewise_int(pv["param_value"], pv["param_type"]), values)
        for sysid, name, value, pos in zip(pv["_sysid"].tolist(), names, values.tolist(),
                                           pv["_pos"].tolist(), strict=True):
            if name.startswith("INS_GYR") or name == autopilot.EKF2_IMU_CTRL:
                self.params.setdefault((sysid, name), []).append((float(value), int(pos)))

    def _param(
        self, sysid: int, name: str, since_pos: int = -1, until_pos: int | None = None
    ) -> float | None:
        """The newest value that arrived after byte position since_pos (and before until_pos)."""
        for value, pos in reversed(self.params.get((sysid, name), ())):
            if until_pos is not None and pos >= until_pos:
                continue
            return value if pos > since_pos else None
        return None

    def gyro_calibration(self, key: StreamKey, since_pos: int = -1, until_pos: int | None = None) -> GyroCal:
        """What the autopilot did to this stream's gyro, from the parameters seen so far (PX4's
        EKF2_IMU_CTRL, else ArduPilot's INS_GYR_CAL); offsets count only if they arrived between
        byte positions since_pos and until_pos (the boot they belong to; until_pos None: the boot
        is still running)."""
        ekf2 = self._param(key.sysid, autopilot.EKF2_IMU_CTRL, until_pos=until_pos)
        if ekf2 is not None:
            removed, note = autopilot.px4_gyro_rule(ekf2, key.message)
            return GyroCal(True, None, note, removed)
        if self.autopilots.get(key.sysid) == autopilot.PX4:
            return GyroCal(False, None, "", False)  # ArduPilot's parameters mean nothing here
        cal = self._param(key.sysid, "INS_GYR_CAL", until_pos=until_pos)
        if cal is None:
            return GyroCal(False, None, "", False)
        if cal == 0:
            return GyroCal(True, None, NO_CALIBRATION, False)
        names = offset_param_names(_imu_index(key.message, key.imu_id))
        vals = [self._param(key.sysid, n, since_pos, until_pos) for n in names]
        if any(v is None for v in vals):
            if cal != 1:
                return GyroCal(False, None, "", False)
            return GyroCal(False, None, (
                "INS_GYR_CAL=1 but INS_GYROFFS_* are not in the log: the boot calibration removed the "
                "Earth rate and cannot be undone (set INS_GYR_CAL=0)"
            ), True)
        offs = np.array(vals, dtype=float)
        if not self.add_back_offsets:
            return GyroCal(True, None, (
                "INS_GYR_CAL=1 and the offsets were not added back: the boot calibration removed "
                "the Earth rate (set INS_GYR_CAL=0)"
            ), cal == 1)
        return GyroCal(True, offs, (
            f"INS_GYR_CAL=1: added back boot gyro offsets {names[0][:-2]}* "
            f"({', '.join(f'{v:.3g}' for v in offs)} rad/s); the residual bias is the raw sensor's"
        ), False)

    # -- samples --------------------------------------------------------------------------------
    def _key(self, message: str, sysid: int, compid: int, imu_id: int) -> StreamKey:
        return StreamKey(IMU_PRIORITY.index(message), message, sysid, compid, imu_id)

    def feed(self, arrays: dict[str, np.ndarray]) -> list[tuple[StreamKey, int, ImuBatch]]:
        """Take one chunk's decoded arrays (name -> structured array); return new samples."""
        hb = arrays.get("HEARTBEAT")
        if hb is not None and hb.size:
            self._take_heartbeats(hb)
        pv = arrays.get("PARAM_VALUE")
        if pv is not None and pv.size:
            self._take_params(pv)
        out: list[tuple[StreamKey, int, ImuBatch]] = []
        for message in IMU_PRIORITY:
            a = arrays.get(message)
            if a is None or a.size == 0:
                continue
            if self.system_id is None:
                self.system_id = int(a["_sysid"][0])
            mine = a["_sysid"] == self.system_id
            if not mine.all():  # copying a structured array is the costly part: only when needed
                ids, counts = np.unique(a["_sysid"][~mine], return_counts=True)
                for sysid, count in zip(ids.tolist(), counts.tolist(), strict=True):
                    key = (message, int(sysid))
                    self.other_systems[key] = self.other_systems.get(key, 0) + int(count)
                a = a[mine]
            compid = a["_compid"]
            ids = a["id"] if "id" in a.dtype.names else None
            if (compid == compid[0]).all() and (ids is None or (ids == ids[0]).all()):
                present = [int(compid[0]) * 256 + (0 if ids is None else int(ids[0]))]  # the usual case
            else:  # one stream per component and IMU id
                group = compid.astype(np.int64) * 256 + (0 if ids is None else ids)
                present = distinct_ints(group)
            for g in present:
                sel = a if len(present) == 1 else a[group == g]
                key = self._key(message, self.system_id, g // 256, g % 256)
                stream = self.streams.setdefault(key, _Stream(key))
                out.extend(self._ingest(stream, sel))
        # Streams still waiting for parameters are released once the parameters arrive.
        for stream in self.streams.values():
            if not stream.released and self.gyro_calibration(stream.key, stream.cal_since_pos,
                                                             stream.cal_until_pos).decided:
                out.extend(self._release(stream))
        return out

    def finish(self) -> list[tuple[StreamKey, int, ImuBatch]]:
        """End of input: what the clocks still hold, and what waits for parameters."""
        out = []
        for stream in self.streams.values():
            out.extend(self._take_runs(stream, self._flush_clock(stream)))
            if not stream.released:
                out.extend(self._release(stream))
        return out

    def _clock(self, stream: _Stream, raw: np.ndarray, cols: _Cols) -> list[tuple[int, _Cols, np.ndarray]]:
        """Put the samples in clock order (companion.stream.clock): (epoch, columns, t_s) runs, strictly
        increasing in time. cols: the rows the clock held from the chunk before (stream.held_cols)
        then the new ones (:func:`_columns`). Samples the clock still holds (reorder window,
        candidates for a new clock) are kept for the next chunk, as plain columns (a structured
        array's concatenation costs ~50 us, too much for the live path's one-sample chunks)."""
        clock = stream.clock
        seq0 = stream.next_seq
        stream.next_seq += raw.shape[0]
        releases = clock.feed(raw, seq0)
        base = stream.held_seq0 if stream.held_cols is not None else seq0
        runs = []
        for epoch, seqs, u in releases:
            k = seqs - base
            lo, hi = int(k[0]), int(k[-1]) + 1
            in_order = hi - lo == k.shape[0] and (k.shape[0] < 3 or (np.diff(k) == 1).all())
            part = _Cols(*(c[lo:hi] if in_order else c[k] for c in cols))
            runs.append((epoch, part, u * (clock.scale_us * 1e-6)))
        oldest = clock.oldest_held()
        stream.held_cols = None if oldest is None else _Cols(*(c[oldest - base:].copy() for c in cols))
        stream.held_seq0 = oldest if oldest is not None else stream.next_seq
        return runs

    def _flush_clock(self, stream: _Stream) -> list[tuple[int, _Cols, np.ndarray]]:
        """End of input: the samples the clock still holds, in order."""
        held = stream.held_cols
        if stream.clock is None or held is None:
            return []
        scale_s = stream.clock.scale_us * 1e-6
        runs = [(epoch, _Cols(*(c[seqs - stream.held_seq0] for c in held)), u * scale_s)
                for epoch, seqs, u in stream.clock.flush()]
        stream.held_cols = None
        return runs

    def _ingest(self, stream: _Stream, a: np.ndarray) -> list[tuple[StreamKey, int, ImuBatch]]:
        if stream.key.message == "HIGHRES_IMU":
            upd = a["fields_updated"].astype(np.int64)
            stale = (upd != 0) & ((upd & HIGHRES_IMU_BITS) != HIGHRES_IMU_BITS)
            n_stale = int(np.count_nonzero(stale))
            if n_stale:
                stream.counters.stale += n_stale
                a = a[~stale]
        ms = "time_boot_ms" in a.dtype.names
        if stream.clock is None:
            stream.clock = StreamClock(scale_us=1000 if ms else 1, wraps=ms, counters=stream.counters)
        raw = (a["time_boot_ms"] if ms else a["time_usec"]).astype(np.int64)
        return self._take_runs(stream, self._clock(stream, raw, _columns(a, stream.held_cols)))

    def _take_runs(self, stream: _Stream, runs) -> list[tuple[StreamKey, int, ImuBatch]]:
        out = []
        for epoch, cols, t_s in runs:
            if epoch != stream.cal_epoch:  # a reboot: this boot's offsets are still to be read
                boot_pos = int(cols.pos[0])
                if not stream.released:  # the old boot's samples: only the old boot's offsets
                    stream.cal_until_pos = boot_pos
                    out.extend(self._release(stream))
                stream.cal_epoch, stream.cal_since_pos, stream.cal_until_pos = epoch, boot_pos, None
                stream.released = False
                stream.offsets_rad_s = None
            x = cols.x
            if stream.key.message != "HIGHRES_IMU":  # int16 mrad/s and mG (ArduPilot scaling)
                x *= _INT16_SCALE
            w, f = x[:, :3], x[:, 3:]  # the two halves of one array, as the pipeline's rows
            self._note_log_time(stream.log_map.setdefault(epoch, []), t_s, cols.log_usec)
            part = (epoch, t_s, w, f)
            if stream.released:
                out.extend(self._emit(stream, *part))
            else:
                stream.held.append(part)
                stream.held_span_s = float(t_s[-1] - stream.held[0][1][0])
                if stream.held_span_s >= PARAM_WAIT_S:
                    out.extend(self._release(stream))
        return out

    @staticmethod
    def _note_log_time(log_map: list[tuple[float, int]], t_s: np.ndarray, log_usec: np.ndarray) -> None:
        if log_map and math.floor(t_s[-1]) <= math.floor(log_map[-1][0]):
            return  # still the second of the last mark (the live path's usual case)
        last = math.floor(log_map[-1][0]) if log_map else math.floor(t_s[0]) - 1
        # one pair a second of IMU time: enough to place a segment in the tlog's time
        marks = second_marks(t_s, last)
        log_map.extend(zip(t_s[marks].tolist(), log_usec[marks].tolist(), strict=True))

    def _release(self, stream: _Stream) -> list[tuple[StreamKey, int, ImuBatch]]:
        """Go on with what the parameters say by now (all of them, or PARAM_WAIT_S of waiting)."""
        cal = self.gyro_calibration(stream.key, stream.cal_since_pos, stream.cal_until_pos)
        stream.offsets_rad_s = cal.offsets
        stream.note = cal.note
        stream.earth_rate_removed = cal.removed
        stream.released = True
        held, stream.held = stream.held, []
        out = []
        for part in held:
            out.extend(self._emit(stream, *part))
        return out

    def _emit(self, stream, epoch: int, t_s, w, f) -> list[tuple[StreamKey, int, ImuBatch]]:
        """One run's samples (all of one clock epoch) as an ImuBatch."""
        if stream.offsets_rad_s is not None:
            w = w + stream.offsets_rad_s  # ArduPilot subtracted them: add back (docs/autopilots.md)
        stream.samples += t_s.shape[0]
        lsb_w, lsb_f = (0.0, 0.0) if stream.key.message == "HIGHRES_IMU" else (1e-3, MILLI_G_M_S2)
        return [(stream.key, epoch, ImuBatch.adopt(  # w, f and t_s are ours alone
            t_s=t_s, omega_b_rad_s=w, f_b_m_s2=f, message=stream.key.message,
            gyro_lsb_rad_s=lsb_w, accel_lsb_m_s2=lsb_f,
            calibration_note=stream.note if stream.earth_rate_removed else "",
            autopilot=self.autopilots.get(stream.key.sysid, autopilot.UNKNOWN),
        ))]

    def newest_time_s(self, key: StreamKey) -> float | None:
        """IMU time (s) of the newest sample of stream key taken in so far (held ones included)."""
        stream = self.streams.get(key)
        if stream is None or stream.clock is None or stream.clock.t_max is None:
            return None
        return stream.clock.t_max * (stream.clock.scale_us * 1e-6)

    def log_span_usec(self, key: StreamKey, t0_s: float, t1_s: float,
                      epoch: int = 0) -> tuple[int, int] | None:
        """The tlog (or arrival) time span of IMU times t0_s..t1_s (a rest), or None."""
        t0, t1 = self.log_time_usec(key, t0_s, epoch), self.log_time_usec(key, t1_s, epoch)
        return None if t0 is None or t1 is None else (t0, t1)

    def log_time_usec(self, key: StreamKey, t_s: float, epoch: int = 0) -> int | None:
        """The tlog time of IMU time t_s of stream key in a clock epoch (nearest once-a-second mark)."""
        marks = self.streams[key].log_map.get(epoch, [])
        if not marks:
            return None
        ts = np.array([m[0] for m in marks])
        i = int(np.clip(np.searchsorted(ts, t_s), 0, len(marks) - 1))
        if i > 0 and abs(ts[i - 1] - t_s) < abs(ts[i] - t_s):
            i -= 1
        return int(marks[i][1] + (t_s - marks[i][0]) * 1e6)


_GYRO_ACC = ("xgyro", "ygyro", "zgyro", "xacc", "yacc", "zacc")
_INT16_SCALE = np.array([1e-3] * 3 + [MILLI_G_M_S2] * 3)  # mrad/s -> rad/s, mG -> m/s^2


class _Cols(NamedTuple):
    """What the ingestion keeps of IMU rows: (n, 6) float64 gyro then acc (the message's units),
    tlog time (us) and byte position."""

    x: np.ndarray
    log_usec: np.ndarray
    pos: np.ndarray


def _gyro_acc_columns_numpy(rows: np.ndarray, x: np.ndarray) -> None:
    """gyro then acc of structured IMU rows into x (n, 6) float64: the reference. Every IMU
    message has the six fields side by side with one type, acc first: two strided (n, 3) views
    converted into place (field by field as a fallback)."""
    fields = [rows.dtype.fields[name] for name in _GYRO_ACC]
    kind, first = fields[3][0], fields[3][1]  # xacc
    side_by_side = all(t == kind and off == first + ((j + 3) % 6) * kind.itemsize
                       for j, (t, off) in enumerate(fields))
    if side_by_side and rows.flags.c_contiguous and rows.shape[0]:
        raw = np.ndarray((rows.shape[0], 6), dtype=kind, buffer=rows, offset=first,
                         strides=(rows.dtype.itemsize, kind.itemsize))
        np.copyto(x[:, :3], raw[:, 3:])  # the exact conversions astype(np.float64) does
        np.copyto(x[:, 3:], raw[:, :3])
    else:
        for j, name in enumerate(_GYRO_ACC):
            x[:, j] = rows[name]


def _gyro_acc_columns(rows: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """gyro and acc as one (n, 6) float64 array: a fresh one, or written into out (n, 6)
    C-contiguous. The compiled kernel when it is on and the rows are contiguous little-endian
    float32 or int16 fields (every IMU message), in one pass over the rows; else
    :func:`_gyro_acc_columns_numpy`. The same floats either way (tests/test_imu.py)."""
    x = np.empty((rows.shape[0], 6)) if out is None else out
    kinds = {rows.dtype.fields[name][0].str for name in _GYRO_ACC}
    if KERNEL.on and rows.flags.c_contiguous and len(kinds) == 1 and kinds <= {"<f4", "<i2"}:
        offsets = tuple(rows.dtype.fields[name][1] for name in _GYRO_ACC)
        KERNEL.module.columns(rows, offsets, "f" if kinds == {"<f4"} else "h", x)
    else:
        _gyro_acc_columns_numpy(rows, x)
    return x


def _columns(rows: np.ndarray, held: _Cols | None) -> _Cols:
    """The held rows (None: none) then the IMU rows' columns, each in one pass: gyro and acc
    converted straight into place behind the held ones; the tlog time and byte position are
    the rows' own int64 fields, read where they are when nothing is held (the runs use them
    at once, and what stays held is copied)."""
    log, pos = rows["_log_usec"], rows["_pos"]
    if held is None:
        return _Cols(_gyro_acc_columns(rows), np.asarray(log, dtype=np.int64),
                     np.asarray(pos, dtype=np.int64))
    k = held.x.shape[0]
    x = np.empty((k + rows.shape[0], 6))
    x[:k] = held.x
    _gyro_acc_columns(rows, x[k:])
    return _Cols(x, np.concatenate([held.log_usec, log.astype(np.int64, copy=False)]),
                 np.concatenate([held.pos, pos.astype(np.int64, copy=False)]))


def _second_marks_numpy(t_s: np.ndarray, last: int) -> np.ndarray:
    """Where the whole second of t_s goes up (index 0: above ``last``): the reference."""
    return np.flatnonzero(np.diff(np.floor(t_s), prepend=last) > 0)


def second_marks(t_s: np.ndarray, last: int) -> np.ndarray:
    """:func:`_second_marks_numpy` of non-decreasing times (a clock run's are increasing): the
    first sample at or after each whole second s, last < s <= t_s[-1], by binary search instead
    of four passes over the samples (floor(t) >= s exactly when t >= s, for a whole s). Times
    that start below ``last``, or that span many more seconds than they have samples, go to the
    reference."""
    n = t_s.shape[0]
    if n < 2 or not math.floor(t_s[0]) >= last or not t_s[-1] - last <= 4 * n:
        return _second_marks_numpy(t_s, last)
    seconds = np.arange(last + 1, math.floor(t_s[-1]) + 1, dtype=np.float64)
    idx = np.searchsorted(t_s, seconds, side="left")
    return idx[np.diff(idx, prepend=-1) > 0]  # a gap of several seconds: one mark


def distinct_ints(values: np.ndarray) -> list[int]:
    """Sorted distinct values of an integer array. Not np.unique: its first call imports numpy.ma
    (15-30 ms of a replay's start-up). One value (the usual case) needs no sort; small
    non-negative ids (system, component, sender keys) a bincount."""
    if values.size == 0:
        return []
    lo, hi = int(values.min()), int(values.max())
    if lo == hi:
        return [lo]
    if lo >= 0 and hi < 1 << 16:
        return np.flatnonzero(np.bincount(values.astype(np.intp, copy=False))).tolist()
    s = np.sort(values)
    return s[np.concatenate(([True], s[1:] != s[:-1]))].tolist()


def best_stream(keys: Iterable[StreamKey], message: str = "auto") -> StreamKey | None:
    """The stream to use: the configured message, or the best present (float first)."""
    keys = sorted(k for k in keys if message in ("auto", k.message))
    return keys[0] if keys else None
