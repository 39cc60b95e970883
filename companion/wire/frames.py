"""Vectorised MAVLink 1/2 frame encoding: message layouts, the X.25 CRC, tlog and live frame writers.

Whole numpy columns in, bytes out, no per-frame Python loop (mavlink.io/en/guide/serialization.html).
"""

from __future__ import annotations

import binascii
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from functools import cache
from typing import Any, NamedTuple

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from companion.wire.layouts import MESSAGES

MAGIC_V1 = 0xFE
MAGIC_V2 = 0xFD
HEADER_LEN_V1 = 6  # magic, len, seq, sysid, compid, msgid
HEADER_LEN_V2 = 10  # magic, len, incompat, compat, seq, sysid, compid, msgid (3 bytes)
CRC_LEN = 2
SIGNATURE_LEN = 13  # link id (1) + timestamp (6) + signature (6); not covered by the CRC
IFLAG_SIGNED = 0x01  # incompat_flags bit 0: frame carries a signature (MAVLink 2 signing)
TLOG_STAMP_LEN = 8  # big-endian uint64 microseconds before each frame in a tlog
MAX_FRAME_LEN = HEADER_LEN_V2 + 255 + CRC_LEN + SIGNATURE_LEN

# Assemble tlog output this many frames at a time to bound the padded scratch matrix.
_ASSEMBLY_ROWS = 1 << 17


class WireError(ValueError):
    """Bad input to the MAVLink codec (unknown message or field, value out of range)."""


SIGNING_KEY_ERROR = "expected 64 hex digits (a 32-byte key)"


def signing_key_from_hex(key_hex: str) -> bytes | None:
    """The 32-byte MAVLink 2 signing secret from 64 hex digits (mavlink.io/en/guide/message_signing),
    or None when the text is not that; each caller says so in its own words."""
    try:
        key = bytes.fromhex(key_hex)
    except (ValueError, TypeError):
        return None
    return key if len(key) == 32 else None


# --- message layouts -------------------------------------------------------------------------


@dataclass(frozen=True)
class Layout:
    """Wire layout of one MAVLink message (from the generated table in layouts.py).

    dtype is a packed structured dtype in wire order covering the full payload (extensions
    included); base_len is the payload length without the MAVLink 2 extension fields.
    """

    msg_id: int
    name: str
    crc_extra: int
    base_len: int
    full_len: int
    fields: tuple[tuple[str, str, int], ...]
    dtype: np.dtype = field(repr=False, compare=False)


def _make_layout(entry: tuple) -> Layout:
    msg_id, name, crc_extra, base_len, full_len, fields = entry
    dtype = np.dtype([(f, dt) if n == 1 else (f, dt, (n,)) for f, dt, n in fields])
    if dtype.itemsize != full_len:
        raise AssertionError(f"layout table broken for {name}: {dtype.itemsize} != {full_len}")
    return Layout(msg_id, name, crc_extra, base_len, full_len, fields, dtype)


_ENTRY_BY_NAME = {e[1]: e for e in MESSAGES}
_ENTRY_BY_ID = {e[0]: e for e in MESSAGES}


@cache
def _layout_of_id(msg_id: int) -> Layout:
    return _make_layout(_ENTRY_BY_ID[msg_id])


def layout(name_or_id: str | int) -> Layout:
    """Layout of a message by name ('HIGHRES_IMU', case-insensitive) or numeric id (105)."""
    if isinstance(name_or_id, str):
        entry = _ENTRY_BY_NAME.get(name_or_id.upper())
    elif isinstance(name_or_id, (int, np.integer)) and not isinstance(name_or_id, bool):
        entry = _ENTRY_BY_ID.get(int(name_or_id))
    else:
        raise WireError(f"message must be a name or an id, got {type(name_or_id).__name__}")
    if entry is None:
        raise WireError(f"unknown MAVLink message {name_or_id!r} (dialect ardupilotmega)")
    return _layout_of_id(entry[0])


def message_names() -> list[str]:
    """All message names the table knows, in id order."""
    return [e[1] for e in MESSAGES]


class Tables(NamedTuple):
    """Dense per-message arrays for the parser: index = position in MESSAGES."""

    index_of_id: np.ndarray  # int32 (max_id + 1,): msg id -> table index, -1 unknown
    msg_id: np.ndarray  # int32
    crc_extra: np.ndarray  # uint8
    base_len: np.ndarray  # int32
    full_len: np.ndarray  # int32
    names: tuple[str, ...]


def _build_tables() -> Tables:
    ids = np.array([e[0] for e in MESSAGES], dtype=np.int32)
    index_of_id = np.full(int(ids.max()) + 1, -1, dtype=np.int32)
    index_of_id[ids] = np.arange(len(ids), dtype=np.int32)
    return Tables(
        index_of_id=index_of_id,
        msg_id=ids,
        crc_extra=np.array([e[2] for e in MESSAGES], dtype=np.uint8),
        base_len=np.array([e[3] for e in MESSAGES], dtype=np.int32),
        full_len=np.array([e[4] for e in MESSAGES], dtype=np.int32),
        names=tuple(e[1] for e in MESSAGES),
    )


TABLES = _build_tables()


# --- CRC-16/MCRF4XX (X.25) ---------------------------------------------------------------------


def _crc_tables() -> tuple[np.ndarray, np.ndarray]:
    """256-entry byte table and 65536-entry two-byte table of the MAVLink X.25 CRC.

    Byte step from MAVLink's crc_accumulate (checksum.h):
        tmp = b ^ (crc & 0xff); tmp ^= (tmp << 4) & 0xff
        crc = (crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)
    which is crc = (crc >> 8) ^ T8[(crc ^ b) & 0xff]. Since the state is 16 bits wide, two bytes
    b0, b1 shift it out entirely: crc = T16[crc ^ (b0 | b1 << 8)], halving the column loop.
    """
    x = np.arange(256, dtype=np.uint32)
    t = x ^ ((x << 4) & 0xFF)
    t8 = (((t << 8) ^ (t << 3) ^ (t >> 4)) & 0xFFFF).astype(np.uint16)
    w = np.arange(65536, dtype=np.uint32)
    first = t8[w & 0xFF].astype(np.uint32)
    t16 = ((first >> 8) ^ t8[((w >> 8) ^ first) & 0xFF]).astype(np.uint16)
    return t8, t16


_T8, _T16 = _crc_tables()

# Row-length groups smaller than this are pooled into one masked pass instead of their own loop.
_MIN_GROUP_ROWS = 512
_CRC_BLOCK_ROWS = 16384


def _crc_step_bytes(crc: np.ndarray, col: np.ndarray) -> np.ndarray:
    return (crc >> 8) ^ _T8[(crc ^ col) & 0xFF]


def _crc_uniform(rows: np.ndarray) -> np.ndarray:
    """CRC state (init 0xFFFF) after all columns of an (N, L) uint8 matrix, 2 bytes per step."""
    n = rows.shape[0]
    if n > _CRC_BLOCK_ROWS:
        # Blocks small enough that the transposed words stay in cache across the column loop.
        return np.concatenate(
            [_crc_uniform(rows[a : a + _CRC_BLOCK_ROWS]) for a in range(0, n, _CRC_BLOCK_ROWS)]
        )
    width = rows.shape[1]
    n_words = width // 2
    crc = np.full(n, 0xFFFF, dtype=np.uint16)
    if n == 0:
        return crc
    if n_words:
        words = np.ascontiguousarray(rows[:, : 2 * n_words]).view("<u2")
        words_t = np.ascontiguousarray(words.T)  # one contiguous column per step
        tmp = np.empty(n, dtype=np.uint16)
        for j in range(n_words):
            np.bitwise_xor(crc, words_t[j], out=tmp)
            np.take(_T16, tmp, out=crc, mode="clip")
    if width % 2:
        crc = _crc_step_bytes(crc, rows[:, -1])
    return crc


def _crc_masked(rows: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """CRC state after each row's first lengths[i] bytes (rows of mixed lengths).

    Rows sorted by length, longest first, so the rows still active at any column are a prefix:
    two-byte steps on that prefix, one byte step for rows ending on an odd byte.
    """
    n = rows.shape[0]
    crc = np.full(n, 0xFFFF, dtype=np.uint16)
    if n == 0:
        return crc
    order = np.argsort(-lengths, kind="stable")
    desc = lengths[order]
    n_words = (int(desc[0]) + 1) // 2
    sorted_rows = np.zeros((n, 2 * n_words), dtype=np.uint8)
    width = min(rows.shape[1], 2 * n_words)
    sorted_rows[:, :width] = rows[order, :width]
    words_t = np.ascontiguousarray(sorted_rows.view("<u2").T)
    # active[m] = number of rows with length >= m
    active = np.searchsorted(-desc, -np.arange(2 * n_words + 1), side="right")
    out = crc
    for j in range(n_words):
        k2, k1 = int(active[2 * j + 2]), int(active[2 * j + 1])
        if k2:
            out[:k2] = _T16[out[:k2] ^ words_t[j, :k2]]
        if k1 > k2:
            out[k2:k1] = _crc_step_bytes(out[k2:k1], sorted_rows[k2:k1, 2 * j])
    result = np.empty(n, dtype=np.uint16)
    result[order] = out
    return result


# Bit-reversed bytes: the MAVLink CRC is the reflected form of CRC-16/CCITT-FALSE (poly 0x1021,
# init 0xFFFF) that binascii.crc_hqx computes, so MCRF4XX(d) = rev16(crc_hqx(rev8(d), 0xFFFF)).
_REV8 = bytes(int(f"{i:08b}"[::-1], 2) for i in range(256))
# Fewer rows than this: one C-level crc_hqx call per row beats numpy's fixed per-call cost
# (a live link feeds a frame or two at a time); more: the column loops below.
_FEW_ROWS = 32


def _crc_few(buf: np.ndarray, starts: np.ndarray, lengths: np.ndarray, extra: np.ndarray) -> np.ndarray:
    """Final CRCs (crc_extra included) of a handful of rows, one binascii call per row."""
    mem = memoryview(buf)
    out = np.empty(starts.shape[0], dtype=np.uint16)
    rows = zip(starts.tolist(), lengths.tolist(), extra.tolist(), strict=True)
    for i, (a, length, e) in enumerate(rows):
        state = binascii.crc_hqx(bytes(mem[a : a + length]).translate(_REV8), 0xFFFF)
        state = binascii.crc_hqx(_REV8[e : e + 1], state)
        out[i] = (_REV8[state & 0xFF] << 8) | _REV8[state >> 8]
    return out


def crc_at(
    buf: np.ndarray, starts: np.ndarray, lengths: np.ndarray, crc_extra: np.ndarray | int
) -> np.ndarray:
    """X.25 CRC of buf[starts[i] : starts[i] + lengths[i]] followed by crc_extra[i], per i.

    buf: flat C-contiguous uint8 with at least lengths[i] + 1 readable bytes after starts[i].
    Rows of one length that are common get a gather + two-byte-step pass of their own; the rare
    rest share one masked pass, so the Python loop runs over columns, never over frames (except
    for a handful of rows, where a C-level CRC per row is cheaper than any numpy call).
    """
    starts = np.asarray(starts, dtype=np.int64)
    lengths = np.asarray(lengths, dtype=np.int64)
    n = starts.shape[0]
    extra = np.broadcast_to(np.asarray(crc_extra, dtype=np.uint8), (n,))
    if n <= _FEW_ROWS:
        return _crc_few(buf, starts, lengths, extra)
    done = np.empty(n, dtype=np.uint16)
    counts = np.bincount(lengths)
    pooled = np.ones(n, dtype=bool)
    for length in np.flatnonzero(counts >= _MIN_GROUP_ROWS).tolist():
        sel = np.flatnonzero(lengths == length)
        # Gather one byte more than covered and put crc_extra there: the CRC then runs over
        # whole rows (an even width is all two-byte steps, and no prefix copy is needed).
        win = sliding_window_view(buf, length + 1)
        for a in range(0, sel.shape[0], _CRC_BLOCK_ROWS):
            blk = sel[a : a + _CRC_BLOCK_ROWS]
            rows = win[starts[blk]]
            rows[:, length] = extra[blk]
            done[blk] = _crc_uniform(rows)
        pooled[sel] = False
    rest = np.flatnonzero(pooled)
    if rest.size > _FEW_ROWS:
        lr = lengths[rest]
        rows = sliding_window_view(buf, max(int(lr.max()), 1))[starts[rest]]
        done[rest] = _crc_step_bytes(_crc_masked(rows, lr), extra[rest])
    elif rest.size:
        done[rest] = _crc_few(buf, starts[rest], lengths[rest], extra[rest])
    return done


def x25_crc(
    rows: np.ndarray, lengths: np.ndarray | None = None, crc_extra: np.ndarray | int = 0
) -> np.ndarray:
    """MAVLink CRC (CRC-16/MCRF4XX, init 0xFFFF) of each row's first lengths[i] bytes + crc_extra.

    rows: uint8 (N, L); lengths: (N,) bytes covered per row (None: all L); crc_extra: one byte per
    row or one for all, appended after the covered bytes (mavlink.io serialization, "CRC_EXTRA").
    Returns uint16 (N,). Vectorised over rows: the Python loop runs over columns only.
    """
    rows = np.asarray(rows)
    if rows.ndim != 2 or rows.dtype != np.uint8:
        raise WireError(f"rows must be a 2-D uint8 array, got {rows.dtype} {rows.shape}")
    n, width = rows.shape
    if lengths is None:
        extra = np.broadcast_to(np.asarray(crc_extra, dtype=np.uint8), (n,))
        return _crc_step_bytes(_crc_uniform(rows), extra)
    lengths = np.asarray(lengths, dtype=np.int64)
    if lengths.shape != (n,) or (n and (lengths.min() < 0 or lengths.max() > width)):
        raise WireError(f"lengths must be (N,) within 0..{width}")
    # Rows laid end to end (+1 byte: crc_at reads one byte past the covered ones).
    flat = np.zeros(n * width + 1, dtype=np.uint8)
    flat[: n * width] = rows.reshape(-1)
    return crc_at(flat, np.arange(n, dtype=np.int64) * width, lengths, crc_extra)


# --- encoding ----------------------------------------------------------------------------------


@dataclass
class Stream:
    """One message type sent by one (sysid, compid) sender: N frames as columns.

    log_time_usec: int64 (N,) microseconds (the tlog stamp, also the merge key across streams);
    fields: message field name -> array broadcastable to (N,) (or (N, k) for array fields);
    missing fields are zero.
    """

    name: str
    log_time_usec: np.ndarray
    fields: Mapping[str, Any] = field(default_factory=dict)
    sysid: int = 1
    compid: int = 1


def _payload_matrix(lay: Layout, fields: Mapping[str, Any], n: int) -> np.ndarray:
    """(N, full_len) uint8 payloads in wire order, little-endian (MAVLink byte order)."""
    rec = np.zeros(n, dtype=lay.dtype)
    known = lay.dtype.names or ()
    for fname, value in fields.items():
        if fname not in known:
            raise WireError(f"{lay.name} has no field {fname!r}; fields: {', '.join(known)}")
        target = lay.dtype.fields[fname][0]
        shape = (n, *target.shape)
        base = target.base
        if base.kind in "iu" and not isinstance(value, np.ndarray):
            # Python ints convert exactly (np.asarray could go through float64 for big ones).
            try:
                arr = np.asarray(value, dtype=base)
            except OverflowError as exc:
                info = np.iinfo(base)
                raise WireError(
                    f"{lay.name}.{fname}: a value is outside {base} range {info.min}..{info.max}"
                ) from exc
            except (ValueError, TypeError) as exc:
                raise WireError(f"{lay.name}.{fname}: not an integer ({base}): {exc}") from exc
        else:
            arr = np.asarray(value)
        if base.kind == "S" and arr.dtype.kind == "U":
            arr = np.char.encode(arr, "ascii")
        if base.kind in "iu" and arr.size and arr.dtype.kind in "iubf":
            if arr.dtype.kind == "f" and not np.isfinite(arr).all():
                raise WireError(f"{lay.name}.{fname}: NaN or inf for integer field ({base})")
            info = np.iinfo(base)
            lo, hi = arr.min(), arr.max()
            if lo < info.min or hi > info.max:
                raise WireError(
                    f"{lay.name}.{fname} values {lo}..{hi} outside {base} range {info.min}..{info.max}"
                )
        try:
            rec[fname] = np.broadcast_to(arr, shape)
        except ValueError as exc:
            raise WireError(f"{lay.name}.{fname}: shape {arr.shape} does not broadcast to {shape}") from exc
    return rec.view(np.uint8).reshape(n, lay.full_len)


def _check_sender(sysid: int, compid: int) -> None:
    for label, v in (("sysid", sysid), ("compid", compid)):
        if not 0 <= int(v) <= 255:
            raise WireError(f"{label} must be 0..255, got {v}")


def _stream_frames(
    lay: Layout, payload: np.ndarray, seq: np.ndarray, sysid: int, compid: int, version: int
) -> tuple[np.ndarray, np.ndarray]:
    """Frames of one stream as a zero-padded (N, W) uint8 matrix plus each frame's length."""
    n = payload.shape[0]
    if version == 1:
        if lay.msg_id > 255:
            raise WireError(f"{lay.name} (id {lay.msg_id}) cannot be sent in MAVLink 1")
        hlen = HEADER_LEN_V1
        plen = np.full(n, lay.base_len, dtype=np.int64)
        width = lay.base_len
        payload = payload[:, :width]
    else:
        hlen = HEADER_LEN_V2
        width = lay.full_len
        # MAVLink 2 drops trailing zero bytes of the payload but always keeps the first byte
        # (mavlink.io/en/guide/serialization.html#payload_truncation).
        nonzero = payload != 0
        last = width - np.argmax(nonzero[:, ::-1], axis=1)
        plen = np.where(nonzero.any(axis=1), last, 1).astype(np.int64)
    frames = np.zeros((n, hlen + width + CRC_LEN), dtype=np.uint8)
    frames[:, 0] = MAGIC_V1 if version == 1 else MAGIC_V2
    frames[:, 1] = plen
    if version == 1:
        frames[:, 2] = seq
        frames[:, 3] = sysid
        frames[:, 4] = compid
        frames[:, 5] = lay.msg_id
    else:
        # bytes 2, 3: incompat and compat flags stay 0 (unsigned)
        frames[:, 4] = seq
        frames[:, 5] = sysid
        frames[:, 6] = compid
        frames[:, 7] = lay.msg_id & 0xFF
        frames[:, 8] = (lay.msg_id >> 8) & 0xFF
        frames[:, 9] = lay.msg_id >> 16
    frames[:, hlen : hlen + width] = payload
    # v2 payload bytes past plen are zero already, so only the CRC position varies per row.
    crc = x25_crc(frames[:, 1 : hlen + width], plen + (hlen - 1), lay.crc_extra)
    rows = np.arange(n)
    frames[rows, hlen + plen] = crc & 0xFF
    frames[rows, hlen + plen + 1] = crc >> 8
    return frames, hlen + plen + CRC_LEN


def _sequence_numbers(sender_key: np.ndarray) -> np.ndarray:
    """0..255 counter per sender, in the given (merged) order."""
    n = sender_key.shape[0]
    order = np.argsort(sender_key, kind="stable")
    sorted_keys = sender_key[order]
    starts = np.flatnonzero(np.r_[True, sorted_keys[1:] != sorted_keys[:-1]])
    group_start = np.repeat(starts, np.diff(np.r_[starts, n]))
    seq = np.empty(n, dtype=np.int64)
    seq[order] = np.arange(n) - group_start
    return (seq & 0xFF).astype(np.uint8)


def _prepare(streams: Iterable[Stream], version: int):
    if version not in (1, 2):
        raise WireError(f"mavlink_version must be 1 or 2, got {version}")
    streams = list(streams)
    prepared = []
    for s in streams:
        if not isinstance(s, Stream):
            raise WireError(f"expected Stream, got {type(s).__name__}")
        lay = layout(s.name)
        t = np.asarray(s.log_time_usec)
        if t.ndim != 1:
            raise WireError(f"{lay.name}: log_time_usec must be 1-D, got shape {t.shape}")
        if t.size and t.dtype.kind not in "iu":
            raise WireError(f"{lay.name}: log_time_usec must be integer microseconds")
        t = t.astype(np.int64)
        if t.size and t.min() < 0:
            raise WireError(f"{lay.name}: log_time_usec must be >= 0")
        _check_sender(s.sysid, s.compid)
        prepared.append((s, lay, t, _payload_matrix(lay, s.fields, t.shape[0])))
    return prepared


def _encode(streams: Iterable[Stream], version: int, stamps: bool) -> tuple[bytes, np.ndarray]:
    """Merged frames (optionally with tlog stamps) as one buffer plus each record's length."""
    prepared = _prepare(streams, version)
    counts = [p[2].shape[0] for p in prepared]
    total = sum(counts)
    if total == 0:
        return b"", np.zeros(0, dtype=np.int64)
    times = np.concatenate([p[2] for p in prepared])
    sender_ids = [(p[0].sysid << 8) | p[0].compid for p in prepared]
    senders = np.repeat(np.array(sender_ids, dtype=np.int32), counts)
    # Stable: equal times keep stream order, then index order (concatenation order).
    order = np.argsort(times, kind="stable")
    merged_pos = np.empty(total, dtype=np.int64)
    merged_pos[order] = np.arange(total)
    seq_merged = _sequence_numbers(senders[order])
    seq_flat = seq_merged[merged_pos]  # per concatenated frame

    prefix = TLOG_STAMP_LEN if stamps else 0
    stream_frames = []
    rec_len = np.empty(total, dtype=np.int64)
    width = 0
    lo = 0
    for (s, lay, _t, payload), c in zip(prepared, counts, strict=True):
        frames, flen = _stream_frames(lay, payload, seq_flat[lo : lo + c], s.sysid, s.compid, version)
        stream_frames.append(frames)
        rec_len[merged_pos[lo : lo + c]] = flen + prefix
        width = max(width, frames.shape[1] + prefix)
        lo += c
    stream_of = np.repeat(np.arange(len(prepared)), counts)[order]
    index_in_stream = (np.arange(total) - np.repeat(np.r_[0, np.cumsum(counts)[:-1]], counts))[order]
    stamp_be = times[order].astype(">u8").view(np.uint8).reshape(total, TLOG_STAMP_LEN)

    out = bytearray()
    cols = np.arange(width)
    for a in range(0, total, _ASSEMBLY_ROWS):
        b = min(a + _ASSEMBLY_ROWS, total)
        block = np.zeros((b - a, width), dtype=np.uint8)
        if stamps:
            block[:, :prefix] = stamp_be[a:b]
        so = stream_of[a:b]
        for k, frames in enumerate(stream_frames):
            sel = np.flatnonzero(so == k)
            if sel.size:
                block[sel, prefix : prefix + frames.shape[1]] = frames[index_in_stream[a:b][sel]]
        # Row-major boolean compaction concatenates each row's first rec_len bytes in order.
        out += block[cols[None, :] < rec_len[a:b, None]].tobytes()
    return bytes(out), rec_len


def encode_tlog(streams: Iterable[Stream], *, mavlink_version: int = 2) -> bytes:
    """A tlog: for each frame an 8-byte big-endian microsecond stamp, then the MAVLink frame.

    Frames of all streams merge in log_time_usec order (stable); sequence numbers run 0..255 per
    (sysid, compid) in merged order. mavlink_version=1 writes v1 frames (ids < 256, base fields).
    """
    data, _ = _encode(streams, mavlink_version, stamps=True)
    return data


def encode_frames(streams: Stream | Iterable[Stream], *, mavlink_version: int = 2) -> list[bytes]:
    """Frames without stamps (for sending live), merged and sequenced as in encode_tlog."""
    if isinstance(streams, Stream):
        streams = [streams]
    data, rec_len = _encode(streams, mavlink_version, stamps=False)
    ends = np.cumsum(rec_len).tolist()
    starts = [0, *ends[:-1]]
    return [data[a:b] for a, b in zip(starts, ends, strict=True)]


def frame_bytes(
    name: str | int,
    seq: int = 0,
    sysid: int = 1,
    compid: int = 1,
    *,
    mavlink_version: int = 2,
    **fields: Any,
) -> bytes:
    """One frame of message `name` with the given field values (others zero)."""
    if mavlink_version not in (1, 2):
        raise WireError(f"mavlink_version must be 1 or 2, got {mavlink_version}")
    if not 0 <= int(seq) <= 255:
        raise WireError(f"seq must be 0..255, got {seq}")
    _check_sender(sysid, compid)
    lay = layout(name)
    payload = _payload_matrix(lay, fields, 1)
    seq_arr = np.array([seq], dtype=np.uint8)
    frames, flen = _stream_frames(lay, payload, seq_arr, sysid, compid, mavlink_version)
    return frames[0, : int(flen[0])].tobytes()
