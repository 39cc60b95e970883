"""Vectorised MAVLink 1/2 parser for tlogs (chunked, bounded memory) and live byte streams.

Every candidate start byte is checked at once (header, length, CRC); only overlapping valid frames
see a sequential pass, so corruption costs just the damaged frames.

The scan and the row decode have an optional compiled kernel (companion/wire/_kernel.c, built by
setup.py when a C compiler is there); this module's numpy code is its reference and fallback, the
two are tested equal (tests/test_wire_kernel.py). COMPANION_KERNEL=numpy in the environment,
or use_kernel(False), forces the numpy path.
"""

from __future__ import annotations

import io
import os
import queue
import sys
import threading
from collections.abc import Iterable, Iterator
from contextlib import closing
from dataclasses import dataclass, field
from functools import cache, cached_property
from typing import BinaryIO

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from companion._kernels import Kernel
from companion.wire.frames import (
    CRC_LEN,
    HEADER_LEN_V1,
    HEADER_LEN_V2,
    IFLAG_SIGNED,
    MAGIC_V1,
    MAGIC_V2,
    SIGNATURE_LEN,
    TABLES,
    TLOG_STAMP_LEN,
    WireError,
    crc_at,
    layout,
)

# Zero bytes kept after the data in every parse buffer, so fixed-width gathers never run off the
# end: a payload gather reads at most 255 bytes past a frame's payload start.
_PAD = 512
DEFAULT_CHUNK_BYTES = 8 << 20
# read_tlog_ahead's first chunk: the caller waits for it with nothing to overlap, so it is small;
# the next ones double up to chunk_bytes.
FIRST_CHUNK_BYTES = 1 << 20

# Frame columns joined to every decoded message array.
FRAME_FIELDS = (("_pos", "<i8"), ("_log_usec", "<i8"), ("_sysid", "u1"), ("_compid", "u1"), ("_seq", "u1"))


class TlogError(Exception):
    """A tlog cannot be read at all (missing, unreadable, not a binary file)."""


@dataclass
class Counters:
    """What a parse saw. crc_failures counts plausible frame headers with a wrong CRC that lie in
    skipped bytes (not inside an accepted frame); bytes_skipped counts bytes in no accepted frame
    or its tlog stamp; bytes_total is what was fed."""

    frames: dict[str, int] = field(default_factory=dict)
    crc_failures: int = 0
    bytes_skipped: int = 0
    signed_frames: int = 0
    bytes_total: int = 0

    @property
    def total_frames(self) -> int:
        return sum(self.frames.values())

    def add(self, other: Counters) -> None:
        for name, n in other.frames.items():
            self.frames[name] = self.frames.get(name, 0) + n
        self.crc_failures += other.crc_failures
        self.bytes_skipped += other.bytes_skipped
        self.signed_frames += other.signed_frames
        self.bytes_total += other.bytes_total


class Batch:
    """Accepted frames of one chunk (or one feed), in byte order, as numpy columns.

    pos: int64 byte offset of each frame's magic byte in the whole input; log_time_usec: int64
    tlog stamp (or the arrival time in stream mode); msg_id, sysid, compid, seq, frame_len
    (bytes incl. CRC and signature), signed (bool). decode(name) gives one message's fields.
    The per-frame header columns are gathered when first asked for (decode gathers them for its
    own frames only): a replay that decodes a few messages never builds them for all frames.
    """

    def __init__(
        self,
        buf: np.ndarray,
        start: np.ndarray,
        base: int,
        stamp_len: int,
        arrival_usec: int,
        table_index: np.ndarray,
        payload_len: np.ndarray,
        header_len: np.ndarray,
        frame_len: np.ndarray,
        signed: np.ndarray,
        counters: Counters,
        names: frozenset[str] | None = None,
    ) -> None:
        self._buf = buf
        self._start = start
        self._base = base
        self._stamp_len = stamp_len
        self._arrival_usec = arrival_usec
        self._tidx = table_index
        self._plen = payload_len
        self._hlen = header_len
        self.frame_len = frame_len
        self.signed = signed
        self.counters = counters
        self.names = names
        self._decoded: dict[str, np.ndarray] = {}

    def _log_usec_of(self, start: np.ndarray) -> np.ndarray:
        """Stamps of the frames at `start`: big-endian uint64 (the caller's assignment converts),
        or the arrival time."""
        if self._stamp_len and start.size:
            return _unaligned(self._buf, ">u8")[start - TLOG_STAMP_LEN]
        return np.full(start.shape[0], self._arrival_usec, dtype=np.int64)

    def _header_byte(self, start: np.ndarray, header_len: np.ndarray, v1_at: int, v2_at: int) -> np.ndarray:
        # v1 header: magic len seq sys comp id; v2: magic len incompat compat seq sys comp id*3
        if start.size and header_len[0] == header_len[-1] and (header_len == header_len[0]).all():
            return self._buf[start + (v1_at if header_len[0] == HEADER_LEN_V1 else v2_at)]
        return self._buf[start + np.where(header_len == HEADER_LEN_V1, v1_at, v2_at)]

    @cached_property
    def pos(self) -> np.ndarray:
        return self._start + self._base

    @cached_property
    def log_time_usec(self) -> np.ndarray:
        return self._log_usec_of(self._start).astype(np.int64)

    @cached_property
    def msg_id(self) -> np.ndarray:
        return TABLES.msg_id[self._tidx]

    @cached_property
    def seq(self) -> np.ndarray:
        return self._header_byte(self._start, self._hlen, 2, 4)

    @cached_property
    def sysid(self) -> np.ndarray:
        return self._header_byte(self._start, self._hlen, 3, 5)

    @cached_property
    def compid(self) -> np.ndarray:
        return self._header_byte(self._start, self._hlen, 4, 6)

    def __len__(self) -> int:
        return int(self._start.shape[0])

    def decode(self, name: str | int) -> np.ndarray:
        """Structured array of message `name`'s fields (wire order) plus FRAME_FIELDS columns.

        Truncated MAVLink 2 payloads and v1 frames without extensions are zero-padded, as
        pymavlink does; char[N] fields are bytes ('S{N}').
        """
        lay = layout(name)
        cached = self._decoded.get(lay.name)
        if cached is not None:
            return cached
        k = TABLES.names.index(lay.name)
        full = lay.full_len
        out_dtype = decoded_dtype(lay.name)
        if _K.on and _LITTLE_ENDIAN:
            out = np.empty(int(np.count_nonzero(self._tidx == k)), dtype=out_dtype)
            _K.module.decode(self._buf, self._tidx, k, self._start, self._hlen, self._plen, self._stamp_len,
                             self._arrival_usec, self._base, full, out)
            self._decoded[lay.name] = out
            return out
        sel = np.flatnonzero(self._tidx == k)
        if sel.size:
            pstart = self._start[sel] + self._hlen[sel]
            # One gather of the whole output row (payload + room for the frame columns, filled
            # below); _PAD guarantees the bytes exist past the last payload.
            rows = sliding_window_view(self._buf, out_dtype.itemsize)[pstart]
            plen = self._plen[sel]
            # Bytes past a short payload are CRC/signature/next frame: MAVLink 2 truncation and
            # v1 frames without extensions mean those fields are zero (as pymavlink pads them).
            for j in range(int(plen.min()), full):
                col = rows[:, j]
                col[plen <= j] = 0
        else:
            rows = np.zeros((0, out_dtype.itemsize), dtype=np.uint8)
        out = rows.view(out_dtype).reshape(-1)
        st, hl = self._start[sel], self._hlen[sel]
        out["_pos"] = st + self._base
        out["_log_usec"] = self._log_usec_of(st)
        out["_sysid"] = self._header_byte(st, hl, 3, 5)
        out["_compid"] = self._header_byte(st, hl, 4, 6)
        out["_seq"] = self._header_byte(st, hl, 2, 4)
        self._decoded[lay.name] = out
        return out

    def arrays(self) -> dict[str, np.ndarray]:
        """Decoded arrays of the names this batch was asked for (all present names if none)."""
        wanted = self.names if self.names is not None else self.message_names()
        return {name: self.decode(name) for name in sorted(wanted)}

    def message_names(self) -> set[str]:
        # bincount, not np.unique: that one's first call imports numpy.ma (15-30 ms)
        return {TABLES.names[i] for i in np.flatnonzero(np.bincount(self._tidx)).tolist()}

    def raw(self, i: int) -> bytes:
        """Frame i exactly as it was on the wire (header to CRC/signature)."""
        a = int(self._start[i])
        return self._buf[a : a + int(self.frame_len[i])].tobytes()

    def raw_frames(self, name: str | None = None) -> list[bytes]:
        """All frames (or those of message `name`) as bytes, for resending them unchanged."""
        if name is None:
            idx = range(len(self))
        else:
            idx = np.flatnonzero(self._tidx == TABLES.names.index(layout(name).name)).tolist()
        return [self.raw(i) for i in idx]


def decoded_dtype(name: str | int) -> np.dtype:
    """Dtype of Batch.decode(name): the packed wire layout followed by FRAME_FIELDS."""
    return _decoded_dtype(layout(name).msg_id)


@cache
def _decoded_dtype(msg_id: int) -> np.dtype:
    lay = layout(msg_id)
    names = list(lay.dtype.names) + [f for f, _ in FRAME_FIELDS]
    formats = [lay.dtype.fields[n][0] for n in lay.dtype.names] + [np.dtype(t) for _, t in FRAME_FIELDS]
    offsets = [lay.dtype.fields[n][1] for n in lay.dtype.names]
    off = lay.full_len
    for _, t in FRAME_FIELDS:
        offsets.append(off)
        off += np.dtype(t).itemsize
    return np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": off})


# --- the core: one buffer -----------------------------------------------------------------------


@dataclass
class _ScanResult:
    start: np.ndarray  # local start of accepted frames
    table_index: np.ndarray
    payload_len: np.ndarray
    header_len: np.ndarray
    frame_len: np.ndarray
    signed: np.ndarray
    foot_start: np.ndarray  # local footprint (stamp + frame) bounds
    foot_end: np.ndarray
    resume: int  # local index of the first undecided candidate (n when none)
    crc_failures: int


def _resolve_overlaps(fs: np.ndarray, fe: np.ndarray, last_end: int) -> np.ndarray:
    """Greedy in start order, as a stream parser would: a frame is accepted unless it overlaps an
    already accepted one. Vectorised: a frame overlapping no earlier valid frame is accepted for
    sure; only runs of frames overlapping earlier ones get a Python pass."""
    n = fs.shape[0]
    if n == 0:
        return np.zeros(0, dtype=bool)
    prev_max = np.maximum.accumulate(np.concatenate(([last_end], fe[:-1])))
    conflict = fs < prev_max
    accept = ~conflict
    if conflict.any():
        prev_i = -2
        cur_end = last_end
        fs_l, fe_l = fs.tolist(), fe.tolist()
        for i in np.flatnonzero(conflict).tolist():
            if i != prev_i + 1:
                # i-1 overlaps nothing before it, so it was accepted and ends after all others.
                cur_end = fe_l[i - 1] if i > 0 else last_end
            if fs_l[i] >= cur_end:
                accept[i] = True
                cur_end = fe_l[i]
            prev_i = i
    return accept


# Parser lookup tables over 16-bit message ids (the dialect's largest id is below 65536; MAVLink 2
# ids with a nonzero third byte are unknown). Unknown ids map to a sentinel index whose length
# limits no frame can meet, so validity is one gather and two compares per candidate.
if int(TABLES.msg_id.max()) >= 1 << 16:
    raise ImportError("message ids >= 65536 need a wider parser lookup table")
_SENTINEL = len(TABLES.names)
_INDEX16 = np.full(1 << 16, _SENTINEL, dtype=np.int32)
_INDEX16[TABLES.msg_id] = np.arange(_SENTINEL, dtype=np.int32)
_FULL_X = np.r_[TABLES.full_len, -1].astype(np.int16)
_BASE_X = np.r_[TABLES.base_len, 1000].astype(np.int16)
_CRC_EXTRA_X = np.r_[TABLES.crc_extra, 0].astype(np.uint8)


def _unaligned(buf: np.ndarray, dtype: str) -> np.ndarray:
    """View of buf with one `dtype` item starting at every byte offset (overlapping, unaligned)."""
    dt = np.dtype(dtype)
    return np.ndarray((buf.shape[0] - dt.itemsize + 1,), dtype=dt, buffer=buf, strides=(1,))


def _scan_numpy(
    buf: np.ndarray, n: int, start_min: int, min_start: int, last_end: int, final: bool, stamp: int
) -> _ScanResult:
    """Find the accepted frames among buf[start_min:n] (buf zero-padded by _PAD after n).

    The numpy reference of the scan (and the fallback when the compiled kernel is not built);
    _scan_kernel computes the same in C, tests/test_wire_kernel.py holds the two equal.

    min_start: lowest allowed local frame start (room for a tlog stamp); last_end: local end of
    the last accepted footprint before this buffer; final: no more bytes will follow, so frames
    cut by the end are rejected instead of deferred; stamp: bytes of stamp before each frame.
    """
    lo = max(start_min, min_start, 0)
    # One compare finds 0xFD and 0xFE, and 0xFF (dropped below with the other bad headers):
    # a single pass over the bytes, half the cost of an exact test for the two magics.
    cand = np.flatnonzero(buf[lo:n] >= MAGIC_V2)
    cand += lo
    # Header bytes 0..7 as one little-endian uint64 and bytes 8..9 as one uint16 per candidate
    # (unaligned overlapping views: one gather each instead of a (k, 10) fancy index).
    w = _unaligned(buf, "<u8")[cand]
    h89 = _unaligned(buf, "<u2")[cand + 8]
    v2 = (w & 0xFF) == MAGIC_V2
    plen = ((w >> 8) & 0xFF).astype(np.int16)
    # v1 msgid: byte 5; v2: bytes 7..9 (byte 9 must be 0: no known id reaches 65536).
    mid = np.where(v2, (w >> 56) | ((h89 & 0xFF).astype(np.uint64) << 8), (w >> 40) & 0xFF)
    tidx = _INDEX16[mid.astype(np.uint16)]
    # v2: 1..full_len (trailing zeros truncated, first byte kept), only the signing flag known
    # (pymavlink rejects other incompat flags). v1: base_len (as the C library sends it) up to
    # full_len (pymavlink's force_mavlink1 packs the extensions too).
    incompat = (w >> 16) & 0xFF
    v2_ok = (plen >= 1) & ((incompat & ~np.uint64(IFLAG_SIGNED)) == 0) & ((h89 >> 8) == 0)
    v1_ok = ((w & 0xFF) == MAGIC_V1) & (plen >= _BASE_X[tidx])
    plausible = (plen <= _FULL_X[tidx]) & np.where(v2, v2_ok, v1_ok)
    # Candidates whose header is not all in the buffer yet: only the last few bytes.
    tail = int(np.searchsorted(cand, n - HEADER_LEN_V2 + 1))
    hlen_all_tail = np.where(v2[tail:], HEADER_LEN_V2, HEADER_LEN_V1)
    hdr_short = cand[tail:] + hlen_all_tail > n
    plausible[tail:] &= ~hdr_short
    resume = n
    if not final and hdr_short.any():
        resume = int(cand[tail + int(np.argmax(hdr_short))])
    pi = np.flatnonzero(plausible)
    cand = cand[pi]
    v2 = v2[pi]
    tidx = tidx[pi]
    plen = plen[pi].astype(np.int64)
    signed = v2 & ((incompat[pi] & IFLAG_SIGNED) != 0)
    hlen = np.where(v2, HEADER_LEN_V2, HEADER_LEN_V1)
    flen = hlen + plen + CRC_LEN
    flen[signed] += SIGNATURE_LEN
    complete = cand + flen <= n
    if not final and not complete.all():
        resume = min(resume, int(cand[int(np.argmax(~complete))]))
    if resume < n:
        k = int(np.searchsorted(cand, resume))
        cand, hlen, plen, tidx, flen, signed, complete = (
            a[:k] for a in (cand, hlen, plen, tidx, flen, signed, complete)
        )
    ci = np.flatnonzero(complete)
    if ci.size == cand.size:
        c, hl, pl = cand, hlen, plen
    else:
        c, hl, pl = cand[ci], hlen[ci], plen[ci]
    covered = hl - 1 + pl  # the CRC covers everything after the magic up to the payload end
    crc = crc_at(buf, c + 1, covered, _CRC_EXTRA_X[tidx[ci]])
    got = _unaligned(buf, "<u2")[c + hl + pl]
    ok = crc == got
    v = ci[ok]
    fs = cand[v] - stamp
    fe = cand[v] + flen[v]
    acc = v[_resolve_overlaps(fs, fe, last_end)]
    if acc.size == cand.size:  # the usual clean case: every plausible candidate is a frame
        afs, afe = fs, fe
    else:
        cand, tidx, plen, hlen, flen, signed = (a[acc] for a in (cand, tidx, plen, hlen, flen, signed))
        afs = cand - stamp
        afe = cand + flen
    bad = c[~ok]
    if bad.size:
        inside = bad < last_end
        if afs.size:
            j = np.searchsorted(afs, bad, side="right") - 1
            inside |= (j >= 0) & (bad < afe[np.maximum(j, 0)])
        crc_failures = int(np.count_nonzero(~inside))
    else:
        crc_failures = 0
    return _ScanResult(
        start=cand,
        table_index=tidx,
        payload_len=plen,
        header_len=hlen,
        frame_len=flen,
        signed=signed,
        foot_start=afs,
        foot_end=afe,
        resume=resume,
        crc_failures=crc_failures,
    )


def _scan_kernel(
    buf: np.ndarray, n: int, start_min: int, min_start: int, last_end: int, final: bool, stamp: int
) -> _ScanResult:
    """_scan_numpy in C (companion/wire/_kernel.c): one pass over the bytes, the GIL released."""
    lo = max(start_min, min_start, 0)
    st, ti, pl, hl, fl, sg, fs, fe, resume, fails = _K.module.scan(buf, n, lo, last_end, final, stamp)
    i64 = np.int64
    return _ScanResult(
        start=np.frombuffer(st, i64),
        table_index=np.frombuffer(ti, np.int32),
        payload_len=np.frombuffer(pl, i64),
        header_len=np.frombuffer(hl, i64),
        frame_len=np.frombuffer(fl, i64),
        signed=np.frombuffer(sg, np.bool_),
        foot_start=np.frombuffer(fs, i64),
        foot_end=np.frombuffer(fe, i64),
        resume=resume,
        crc_failures=fails,
    )


_K = Kernel("companion.wire._kernel", ("configure", "scan", "decode"))
if _K.module is not None:
    _K.module.configure(_INDEX16.tobytes(), _FULL_X.tobytes(), _BASE_X.tobytes(), _CRC_EXTRA_X.tobytes())
# The kernel's decode writes _pos and _log_usec ('<i8') in the host's byte order.
_LITTLE_ENDIAN = sys.byteorder == "little"


def kernel_available() -> bool:
    """True when the compiled scan kernel is built and importable."""
    return _K.available


def use_kernel(on: bool) -> bool:
    """Parse with the compiled kernel (True) or the numpy reference (False) from now on, in every
    thread; returns the previous choice. Asking for the kernel when it is not built raises."""
    return _K.use(on)


def kernel_in_use() -> bool:
    return _K.on


def _scan(
    buf: np.ndarray, n: int, start_min: int, min_start: int, last_end: int, final: bool, stamp: int
) -> _ScanResult:
    scan = _scan_kernel if _K.on else _scan_numpy
    return scan(buf, n, start_min, min_start, last_end, final, stamp)


class _Parser:
    """Incremental state shared by the tlog reader and the stream parser: the carried tail."""

    def __init__(self, stamp: int, names: frozenset[str] | None) -> None:
        self._stamp = stamp
        self._names = names
        self._carry = np.zeros(0, dtype=np.uint8)
        self._base = 0  # global offset of carry[0]
        self._resume = 0  # global offset of the first undecided byte
        self._last_end = 0  # global end of the last accepted footprint
        self._total = 0

    def buffer(self, extra: int) -> tuple[np.ndarray, int]:
        """A fresh buffer holding the carry, with room for `extra` new bytes + padding.

        Not zeroed (a big np.zeros per chunk costs more than parsing a small file): parse()
        zeroes the padding after the bytes actually filled."""
        nc = self._carry.shape[0]
        buf = np.empty(nc + extra + _PAD, dtype=np.uint8)
        buf[:nc] = self._carry
        return buf, nc

    def parse(self, buf: np.ndarray, n: int, final: bool, arrival_usec: int | None) -> Batch:
        base = self._base
        self._total = base + n
        buf[n : n + _PAD] = 0
        res = _scan(
            buf,
            n,
            start_min=self._resume - base,
            min_start=self._stamp - base,
            last_end=self._last_end - base,
            final=final,
            stamp=self._stamp,
        )
        prev_end = self._last_end
        if res.foot_end.size:
            self._last_end = base + int(res.foot_end[-1])
        # Skipped bytes: gaps between consecutive accepted footprints (they never overlap);
        # at the end of input also the tail after the last one.
        if res.foot_start.size:
            ends = np.concatenate(([prev_end - base], res.foot_end[:-1]))
            skipped = int((res.foot_start - ends).sum())
        else:
            skipped = 0
        if final:
            skipped += max(self._total - self._last_end, 0)
        counts = np.bincount(res.table_index, minlength=len(TABLES.names))
        frames = {TABLES.names[i]: int(counts[i]) for i in np.flatnonzero(counts).tolist()}
        counters = Counters(
            frames=frames,
            crc_failures=res.crc_failures,
            bytes_skipped=skipped,
            signed_frames=int(np.count_nonzero(res.signed)),
            bytes_total=n - (self._carry.shape[0]),
        )
        batch = Batch(
            buf,
            res.start,
            base,
            self._stamp,
            arrival_usec or 0,
            res.table_index,
            res.payload_len,
            res.header_len,
            res.frame_len,
            res.signed,
            counters,
            self._names,
        )
        # Carry from the first undecided candidate, with the stamp bytes before it.
        resume_g = base + res.resume
        keep_from = max(resume_g - self._stamp, base)
        self._carry = buf[keep_from - base : n].copy()
        self._base = keep_from
        self._resume = resume_g
        return batch


def _check_names(names: Iterable[str] | None) -> frozenset[str] | None:
    if names is None:
        return None
    if isinstance(names, str):
        names = [names]
    try:
        return frozenset(layout(n).name for n in names)
    except WireError as exc:
        raise TlogError(str(exc)) from exc


def _open(source: str | os.PathLike | BinaryIO) -> tuple[BinaryIO, bool]:
    if isinstance(source, (str, os.PathLike)):
        try:
            return open(source, "rb"), True  # closed by read_tlog's finally
        except OSError as exc:
            raise TlogError(f"cannot open tlog {os.fspath(source)!r}: {exc.strerror}") from exc
    if isinstance(source, io.TextIOBase) or not hasattr(source, "read"):
        raise TlogError(f"need a path or a binary file, got {type(source).__name__}")
    return source, False


def _read_into(f: BinaryIO, view: memoryview) -> int:
    """Fill view from f until full or end of file; returns bytes read."""
    got = 0
    readinto = getattr(f, "readinto", None)
    while got < len(view):
        if readinto is not None:
            k = readinto(view[got:])
        else:
            data = f.read(len(view) - got)
            if not isinstance(data, (bytes, bytearray)):
                raise TlogError(f"file returned {type(data).__name__}, not bytes: open it in 'rb'")
            k = len(data)
            view[got : got + k] = data
        if not k:
            break
        got += k
    return got


def read_tlog(
    source: str | os.PathLike | BinaryIO,
    *,
    chunk_bytes: int = DEFAULT_CHUNK_BYTES,
    names: Iterable[str] | None = None,
    first_chunk_bytes: int | None = None,
) -> Iterator[Batch]:
    """Parse a tlog (8-byte big-endian microsecond stamp before each frame) chunk by chunk.

    Memory is bounded by chunk_bytes (plus a carried tail under 300 bytes); a frame spanning a
    chunk boundary is seen exactly once. Garbage or truncation yields fewer frames and more
    skipped bytes, never an exception; a missing or unreadable file raises TlogError.
    names: messages the caller wants decoded (Batch.arrays); every valid frame is still counted.
    first_chunk_bytes: a smaller first chunk (the next ones double up to chunk_bytes), so that a
    caller overlapping its work with the parse gets the first batch sooner.
    """
    if int(chunk_bytes) < 1:
        raise TlogError(f"chunk_bytes must be >= 1, got {chunk_bytes}")
    wanted = _check_names(names)
    size = min(int(first_chunk_bytes or chunk_bytes), int(chunk_bytes))
    if size < 1:
        raise TlogError(f"first_chunk_bytes must be >= 1, got {first_chunk_bytes}")
    f, owned = _open(source)
    try:
        parser = _Parser(TLOG_STAMP_LEN, wanted)
        while True:
            buf, nc = parser.buffer(size)
            try:
                got = _read_into(f, memoryview(buf)[nc : nc + size])
            except OSError as exc:
                raise TlogError(f"cannot read tlog: {exc}") from exc
            final = got < size
            batch = parser.parse(buf, nc + got, final, None)
            yield batch
            if final:
                return
            size = min(2 * size, int(chunk_bytes))
    finally:
        if owned:
            f.close()


def read_tlog_ahead(
    source: str | os.PathLike | BinaryIO,
    *,
    chunk_bytes: int = DEFAULT_CHUNK_BYTES,
    names: Iterable[str] | None = None,
    depth: int = 2,
    first_chunk_bytes: int = FIRST_CHUNK_BYTES,
) -> Iterator[Batch]:
    """read_tlog with the next chunks parsed and decoded (Batch.arrays) in a background thread.

    numpy releases the GIL in its array loops, so the parse of chunk k + 1 runs on another core
    while the caller works on chunk k. At most ``depth`` decoded chunks wait (memory stays
    bounded); errors (TlogError) reach the caller at the chunk where they happened; closing the
    iterator early stops the thread. The first chunk is first_chunk_bytes (the caller has
    nothing to do until it comes), the next ones double up to chunk_bytes.
    """
    ready: queue.Queue = queue.Queue(maxsize=max(1, int(depth)))
    stop = threading.Event()

    def hand_over(item: tuple) -> bool:
        while not stop.is_set():  # bounded: the consumer takes items or sets stop
            try:
                ready.put(item, timeout=0.05)
                return True
            except queue.Full:
                continue
        return False

    def produce() -> None:
        try:
            with closing(read_tlog(source, chunk_bytes=chunk_bytes, names=names,
                                   first_chunk_bytes=first_chunk_bytes)) as batches:
                for batch in batches:
                    batch.arrays()
                    if not hand_over(("batch", batch)):
                        return
            hand_over(("end", None))
        except BaseException as exc:  # re-raised in the consumer
            hand_over(("error", exc))

    # Cleanup is the finally below (stop, then join); daemon only so that an iterator nobody
    # closes cannot hold the interpreter at exit.
    worker = threading.Thread(target=produce, name="tlog-reader", daemon=True)
    worker.start()
    try:
        while True:
            kind, value = ready.get()
            if kind == "batch":
                yield value
            elif kind == "error":
                raise value
            else:
                return
    finally:
        stop.set()
        worker.join()


def scan_tlog(
    source: str | os.PathLike | BinaryIO,
    names: Iterable[str],
    *,
    chunk_bytes: int = DEFAULT_CHUNK_BYTES,
) -> tuple[dict[str, np.ndarray], Counters]:
    """Whole-log convenience: {name: all decoded frames of that message}, total counters.

    The result grows with the log (about its HIGHRES_IMU share of the file size); the parse
    itself stays within one chunk. For logs larger than memory iterate read_tlog instead.
    """
    wanted = _check_names(names) or frozenset()
    out = {name: _Growing(decoded_dtype(name)) for name in wanted}
    total = Counters()
    size = _source_size(source)
    for batch in read_tlog(source, chunk_bytes=chunk_bytes, names=wanted):
        total.add(batch.counters)
        # Expected share of the whole file, so the output is sized about once, not regrown.
        scale = size / total.bytes_total if size and total.bytes_total else 1.0
        for name in wanted:
            out[name].append(batch.decode(name), scale)
    return {name: g.result() for name, g in out.items()}, total


def _source_size(source: str | os.PathLike | BinaryIO) -> int | None:
    try:
        if isinstance(source, (str, os.PathLike)):
            return os.stat(source).st_size
        return os.fstat(source.fileno()).st_size
    except (OSError, AttributeError, ValueError, io.UnsupportedOperation):
        return None


class _Growing:
    """Append-only array grown in place (ndarray.resize reallocates, and large reallocations are
    remapped rather than copied), so the peak stays near the result instead of twice it."""

    def __init__(self, dtype: np.dtype) -> None:
        self._dtype = dtype
        self._raw = np.zeros(0, dtype=np.uint8)
        self._used = 0

    def append(self, part: np.ndarray, scale: float = 1.0) -> None:
        """Append; scale = expected final size / size so far (reserves that much, +5 %)."""
        raw = part.view(np.uint8).reshape(-1)
        need = self._used + raw.shape[0]
        if need > self._raw.shape[0]:
            guess = int(need * scale * 1.05)
            self._raw.resize(max(need, self._raw.shape[0] * 3 // 2, guess), refcheck=False)
        self._raw[self._used : need] = raw
        self._used = need

    def result(self) -> np.ndarray:
        self._raw.resize(self._used, refcheck=False)
        return self._raw.view(self._dtype)


class StreamParser:
    """Parser for a live MAVLink byte stream (UDP datagrams, serial reads): no stamps.

    feed() keeps an incomplete frame (under 300 bytes) for the next call; frames get the
    arrival time the caller gives (microseconds, any clock it chooses). Skipped bytes are
    counted once the next accepted frame shows where the gap ends.
    """

    def __init__(self, names: Iterable[str] | None = None) -> None:
        self._parser = _Parser(0, _check_names(names))

    def feed(self, data: bytes | bytearray | memoryview, arrival_usec: int = 0) -> Batch:
        raw = np.frombuffer(data, dtype=np.uint8)
        buf, nc = self._parser.buffer(raw.shape[0])
        buf[nc : nc + raw.shape[0]] = raw
        return self._parser.parse(buf, nc + raw.shape[0], False, int(arrival_usec))

    @property
    def pending_bytes(self) -> int:
        """Bytes held back (a frame begun but not complete yet)."""
        return int(self._parser._carry.shape[0])
