"""Seeded, pure link faults on tlog bytes (random/bursty/outage loss, repeats, swaps, bit flips, wild
IMU stamps re-encoded with a valid CRC): split_records -> steps returning (records, count) -> degrade.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from companion.wire.frames import (
    CRC_LEN,
    HEADER_LEN_V1,
    HEADER_LEN_V2,
    IFLAG_SIGNED,
    MAGIC_V1,
    MAGIC_V2,
    SIGNATURE_LEN,
    TLOG_STAMP_LEN,
    WireError,
    frame_bytes,
    layout,
)
from sitl_replay.messages import IMU_MESSAGES

Record = tuple[int, bytes]  # (tlog stamp, microseconds since the Unix epoch; one MAVLink frame)
IMU_NAMES: tuple[str, ...] = IMU_MESSAGES
DEFAULT_WILD_VALUES: tuple[str | float, ...] = (10.0, "zero", "max")

# --- records ------------------------------------------------------------------------------------


def split_records(data: bytes) -> list[Record]:
    """Walk a well-formed tlog: each record is an 8-byte big-endian stamp and one v1/v2 frame.

    A frame's length comes from its header (payload length, MAVLink 2 signature flag), so unknown
    message ids split fine. ValueError names the offset of a bad magic byte or a truncated record.
    """
    data = bytes(data)
    out: list[Record] = []
    pos, n = 0, len(data)
    while pos < n:
        head = pos + TLOG_STAMP_LEN
        if n - head < HEADER_LEN_V1:
            raise ValueError(f"truncated tlog record at offset {pos} ({n - pos} bytes left)")
        magic, payload_len = data[head], data[head + 1]
        if magic == MAGIC_V1:
            frame_len = HEADER_LEN_V1 + payload_len + CRC_LEN
        elif magic == MAGIC_V2:
            if n - head < HEADER_LEN_V2:
                raise ValueError(f"truncated tlog record at offset {pos} ({n - pos} bytes left)")
            signed = data[head + 2] & IFLAG_SIGNED
            frame_len = HEADER_LEN_V2 + payload_len + CRC_LEN + (SIGNATURE_LEN if signed else 0)
        else:
            raise ValueError(f"no MAVLink frame at offset {head} (byte 0x{magic:02x}, expected 0xFE/0xFD)")
        end = head + frame_len
        if end > n:
            raise ValueError(f"truncated tlog record at offset {pos} (frame needs {frame_len} bytes)")
        out.append((int.from_bytes(data[pos:head], "big"), data[head:end]))
        pos = end
    return out


def join_records(records: Iterable[Record]) -> bytes:
    """The tlog bytes of a record list (inverse of split_records)."""
    return b"".join(stamp_usec.to_bytes(TLOG_STAMP_LEN, "big") + frame for stamp_usec, frame in records)


def frame_msg_id(frame: bytes) -> int:
    if frame[0] == MAGIC_V1:
        return frame[5]
    return frame[7] | frame[8] << 8 | frame[9] << 16


def frame_name(frame: bytes) -> str | None:
    """Message name of a frame, None for an id the dialect does not know."""
    try:
        return layout(frame_msg_id(frame)).name
    except WireError:
        return None


def count_names(records: Iterable[Record]) -> dict[str, int]:
    """Frames per message name ('?' for unknown ids), sorted by name."""
    counts = Counter(frame_name(f) or "?" for _, f in records)
    return dict(sorted(counts.items()))


def _wanted(names: Iterable[str] | None) -> frozenset[str] | None:
    return None if names is None else frozenset(layout(n).name for n in names)


def _selected(records: Sequence[Record], names: Iterable[str] | None) -> list[int]:
    """Indices of the records a step applies to: frames of `names` (None: every frame)."""
    wanted = _wanted(names)
    if wanted is None:
        return list(range(len(records)))
    return [i for i, (_, f) in enumerate(records) if frame_name(f) in wanted]


def _check_fraction(fraction: float, label: str = "fraction") -> float:
    if not 0.0 <= fraction <= 1.0:
        raise ValueError(f"{label} must be in [0, 1], got {fraction}")
    return float(fraction)


def _without(records: Sequence[Record], lost: Iterable[int]) -> tuple[list[Record], int]:
    gone = set(lost)
    return [r for i, r in enumerate(records) if i not in gone], len(gone)


# --- loss ---------------------------------------------------------------------------------------


def drop_random(
    records: Sequence[Record],
    fraction: float,
    rng: np.random.Generator,
    names: Iterable[str] | None = IMU_NAMES,
) -> tuple[list[Record], int]:
    """Drop each selected frame independently with probability `fraction`; returns (records, dropped)."""
    _check_fraction(fraction)
    sel = _selected(records, names)
    lost = np.asarray(sel)[rng.random(len(sel)) < fraction] if sel else []
    return _without(records, lost)


def gilbert_elliott_probs(mean_loss: float, mean_burst: float) -> tuple[float, float]:
    """Transition probabilities (p = P(good -> bad), r = P(bad -> good)) per frame of the two-state
    Gilbert-Elliott channel (good: nothing lost, bad: everything lost).

    A bad run lasts a geometric number of frames with mean 1 / r, and the stationary share of bad
    frames is p / (p + r); so r = 1 / mean_burst and p = mean_loss * r / (1 - mean_loss).
    Needs 0 <= mean_loss < 1, mean_burst >= 1 and p <= 1 (mean_loss <= mean_burst / (1 + mean_burst)).
    """
    if not 0.0 <= mean_loss < 1.0:
        raise ValueError(f"mean loss must be in [0, 1), got {mean_loss}")
    if not mean_burst >= 1.0:
        raise ValueError(f"mean burst length must be >= 1 frame, got {mean_burst}")
    r = 1.0 / mean_burst
    p = mean_loss * r / (1.0 - mean_loss)
    if p > 1.0:
        raise ValueError(f"mean loss {mean_loss} is out of reach with bursts of {mean_burst} frames")
    return p, r


class GilbertElliott:
    """The bursty loss process, one step per frame: lost(u) with u uniform in [0, 1).

    The start state is drawn from the stationary distribution, so loss is stationary from frame 0.
    """

    def __init__(self, mean_loss: float, mean_burst: float, rng: np.random.Generator) -> None:
        self.p_good_to_bad, self.p_bad_to_good = gilbert_elliott_probs(mean_loss, mean_burst)
        self.bad = bool(rng.random() < mean_loss)

    def lost(self, u: float) -> bool:
        """Advance one frame: move by the transition probabilities, then the frame is lost iff bad."""
        self.bad = (u >= self.p_bad_to_good) if self.bad else (u < self.p_good_to_bad)
        return self.bad


def drop_bursty(
    records: Sequence[Record],
    mean_loss: float,
    mean_burst: float,
    rng: np.random.Generator,
    names: Iterable[str] | None = IMU_NAMES,
) -> tuple[list[Record], int]:
    """Gilbert-Elliott loss over the selected frames (others pass and do not advance the chain):
    long-run lost share mean_loss, mean run of consecutive lost frames mean_burst (see
    gilbert_elliott_probs). Returns (records, dropped)."""
    sel = _selected(records, names)
    chain = GilbertElliott(mean_loss, mean_burst, rng)
    u = rng.random(len(sel))
    return _without(records, [i for i, ui in zip(sel, u.tolist(), strict=True) if chain.lost(ui)])


def drop_outage(
    records: Sequence[Record], start_s: float, duration_s: float, names: Iterable[str] | None = IMU_NAMES
) -> tuple[list[Record], int]:
    """Drop the selected frames whose tlog stamp lies in [t0 + start_s, t0 + start_s + duration_s),
    t0 the first record's stamp (tlog time, not IMU time). Returns (records, dropped)."""
    if duration_s < 0:
        raise ValueError(f"outage duration must be >= 0 s, got {duration_s}")
    if not records:
        return [], 0
    lo_usec = records[0][0] + round(start_s * 1e6)
    hi_usec = lo_usec + round(duration_s * 1e6)
    sel = _selected(records, names)
    return _without(records, [i for i in sel if lo_usec <= records[i][0] < hi_usec])


# --- duplication and reordering -------------------------------------------------------------------


def repeat_frames(
    records: Sequence[Record],
    fraction: float,
    rng: np.random.Generator,
    names: Iterable[str] | None = IMU_NAMES,
) -> tuple[list[Record], int]:
    """Each selected frame is, with probability `fraction`, followed by an identical copy (same
    stamp, same bytes). Returns (records, repeated)."""
    _check_fraction(fraction)
    sel = _selected(records, names)
    twice = set(np.asarray(sel)[rng.random(len(sel)) < fraction].tolist()) if sel else set()
    out: list[Record] = []
    for i, r in enumerate(records):
        out.append(r)
        if i in twice:
            out.append(r)
    return out, len(twice)


def swap_adjacent(
    records: Sequence[Record],
    fraction: float,
    rng: np.random.Generator,
    names: Iterable[str] | None = IMU_NAMES,
) -> tuple[list[Record], int]:
    """Neighbouring selected frames exchange places: walking the selected frames, each one (with
    the next) is swapped with probability `fraction`; pairs never overlap, so a frame moves by one
    selected position at most. Stamps stay where they were (the stamp list is unchanged, the
    frames are permuted). Returns (records, swapped pairs)."""
    _check_fraction(fraction)
    sel = _selected(records, names)
    u = rng.random(len(sel)).tolist()
    out = list(records)
    k = swaps = 0
    while k + 1 < len(sel):
        if u[k] < fraction:
            i, j = sel[k], sel[k + 1]
            out[i], out[j] = (records[i][0], records[j][1]), (records[j][0], records[i][1])
            swaps += 1
            k += 2
        else:
            k += 1
    return out, swaps


# --- corruption -----------------------------------------------------------------------------------


def flip_bytes(
    records_or_bytes: Sequence[Record] | bytes, fraction: float, rng: np.random.Generator
) -> tuple[bytes, int]:
    """Flip one random bit in each of round(fraction * size) distinct random bytes of the whole
    file (stamps included, so CRCs fail and stamps may jump). Returns (bytes, flipped bytes)."""
    _check_fraction(fraction)
    data = records_or_bytes
    if not isinstance(data, (bytes, bytearray)):
        data = join_records(data)
    buf = np.frombuffer(bytes(data), dtype=np.uint8).copy()
    k = round(fraction * buf.shape[0])
    where = rng.choice(buf.shape[0], size=k, replace=False)
    buf[where] ^= (1 << rng.integers(0, 8, size=k)).astype(np.uint8)
    return buf.tobytes(), k


def _time_field(name: str) -> tuple[str, float] | None:
    """The message's own time field and its units per second (HIGHRES_IMU/RAW_IMU time_usec,
    SCALED_IMU* time_boot_ms), or None."""
    fields = layout(name).dtype.names or ()
    if "time_usec" in fields:
        return "time_usec", 1e6
    if "time_boot_ms" in fields:
        return "time_boot_ms", 1e3
    return None


def _restampable(frame: bytes) -> bool:
    """An unsigned frame of a message with its own time field."""
    name = frame_name(frame)
    signed = frame[0] == MAGIC_V2 and frame[2] & IFLAG_SIGNED
    return name is not None and not signed and _time_field(name) is not None


def _header(frame: bytes) -> tuple[int, int, int, int, int]:
    """(MAVLink version, header length, seq, sysid, compid) of a frame."""
    if frame[0] == MAGIC_V1:
        return 1, HEADER_LEN_V1, frame[2], frame[3], frame[4]
    return 2, HEADER_LEN_V2, frame[4], frame[5], frame[6]


def restamp_frame(frame: bytes, value: str | float) -> tuple[bytes, int]:
    """The frame with its own time field set to a wild value, re-encoded with a valid CRC (same
    seq, sysid, compid and MAVLink version). value: "zero", "max" (the field's maximum, 2^64-1 or
    2^32-1) or an offset in seconds added to the frame's time (clipped to the field's range).
    Returns (frame, new field value)."""
    name = frame_name(frame)
    tf = _time_field(name) if name else None
    if tf is None:
        raise ValueError(f"{name or 'unknown message'} has no time_usec/time_boot_ms field")
    field_name, per_s = tf
    version, header_len, seq, sysid, compid = _header(frame)
    if version == 2 and frame[2] & IFLAG_SIGNED:
        raise ValueError("a signed frame cannot be re-stamped (its signature would no longer match)")
    lay = layout(name)
    payload = frame[header_len : header_len + frame[1]].ljust(lay.full_len, b"\0")
    rec = np.frombuffer(payload, dtype=lay.dtype)[0]
    fields = {f: rec[f] for f in lay.dtype.names}
    top = int(np.iinfo(lay.dtype.fields[field_name][0]).max)
    if value == "zero":
        new = 0
    elif value == "max":
        new = top
    elif isinstance(value, (int, float)) and not isinstance(value, bool):
        new = min(max(int(fields[field_name]) + round(value * per_s), 0), top)
    else:
        raise ValueError(f"wild value must be 'zero', 'max' or seconds, got {value!r}")
    fields[field_name] = new
    return frame_bytes(name, seq, sysid, compid, mavlink_version=version, **fields), new


def restamp_wild(
    records: Sequence[Record],
    count_or_fraction: int | float,
    rng: np.random.Generator,
    values: Sequence[str | float] = DEFAULT_WILD_VALUES,
    names: Iterable[str] | None = IMU_NAMES,
) -> tuple[list[Record], int]:
    """Give some selected frames a wild value in their own IMU time field (restamp_frame, valid
    CRC; the tlog stamp stays). An int is a count (capped at the frames available), a float in
    [0, 1] a fraction of them; each frame draws its value from `values`. Returns (records, restamped).
    """
    eligible = [i for i in _selected(records, names) if _restampable(records[i][1])]
    if isinstance(count_or_fraction, float):
        k = round(_check_fraction(count_or_fraction) * len(eligible))
    elif count_or_fraction < 0:
        raise ValueError(f"count must be >= 0, got {count_or_fraction}")
    else:
        k = min(int(count_or_fraction), len(eligible))
    if not values:
        raise ValueError("no wild values to choose from")
    picks = np.sort(rng.choice(len(eligible), size=k, replace=False))
    which = rng.integers(0, len(values), size=k)
    out = list(records)
    for p, v in zip(picks.tolist(), which.tolist(), strict=True):
        i = eligible[p]
        out[i] = (records[i][0], restamp_frame(records[i][1], values[v])[0])
    return out, k


# --- composition ----------------------------------------------------------------------------------

# step name -> (function, report key, takes the rng)
STEPS: dict[str, tuple[Callable[..., tuple[Any, int]], str, bool]] = {
    "drop_random": (drop_random, "dropped", True),
    "drop_bursty": (drop_bursty, "dropped", True),
    "drop_outage": (drop_outage, "dropped", False),
    "repeat_frames": (repeat_frames, "repeated", True),
    "swap_adjacent": (swap_adjacent, "swapped_pairs", True),
    "restamp_wild": (restamp_wild, "restamped", True),
    "flip_bytes": (flip_bytes, "flipped_bytes", True),
}


def degrade(
    data: bytes, spec: Sequence[tuple[str, Mapping[str, Any]]], seed: int = 0
) -> tuple[bytes, dict[str, Any]]:
    """Apply steps [(name, keyword arguments), ...] in order with one Generator(seed); return the
    degraded tlog and a report: totals per event kind, each step with its count, and frames per
    message before and after (counted before flip_bytes, which must be the last step)."""
    rng = np.random.default_rng(seed)
    records = split_records(data)
    report: dict[str, Any] = {"seed": seed, "records_in": len(records), "bytes_in": len(data)}
    report.update(dict.fromkeys(sorted({key for _, key, _ in STEPS.values()}), 0))
    frames_in = count_names(records)
    steps = []
    out: bytes | None = None
    for n, (name, kwargs) in enumerate(spec):
        if name not in STEPS:
            raise ValueError(f"unknown degrade step {name!r}; choose from {', '.join(STEPS)}")
        if name == "flip_bytes" and n != len(spec) - 1:
            raise ValueError("flip_bytes must be the last step (records cannot be split after it)")
        func, key, uses_rng = STEPS[name]
        extra = {"rng": rng} if uses_rng else {}
        result, changed = func(records, **kwargs, **extra)
        if name == "flip_bytes":
            out = result
        else:
            records = result
        report[key] += changed
        steps.append({"step": name, **{k: _plain(v) for k, v in kwargs.items()}, "changed": changed})
    if out is None:
        out = join_records(records)
    report.update(
        records_out=len(records),
        bytes_out=len(out),
        frames_in=frames_in,
        frames_out=count_names(records),
        steps=steps,
    )
    return out, report


def _plain(value: Any) -> Any:
    """JSON-friendly copy of a step argument (name sets and tuples become lists)."""
    if isinstance(value, (set, frozenset)):
        return sorted(value)
    if isinstance(value, tuple):
        return list(value)
    return value
