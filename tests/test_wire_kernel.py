"""The compiled tlog kernel (companion/wire/_kernel.c) against its numpy reference in reader.py.

Truth: reader._scan_numpy and the numpy Batch.decode, which tests/test_wire_reader.py holds
against pymavlink; here the kernel must give the same frames, CRC verdicts, resume points,
counters and decoded bytes on real logs and on damaged input (flipped bytes, truncation, garbage
between frames, MAVLink 1 and 2, signed frames), and pymavlink's own X.25 CRC.
"""

from __future__ import annotations

import io
import itertools
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as dialect

from companion.wire import reader
from companion.wire.frames import TABLES, layout
from companion.wire.reader import StreamParser, read_tlog

ROOT = Path(__file__).resolve().parent.parent
REAL_LOGS = [ROOT / "tests" / "data" / "arducopter_flight.tlog",
             ROOT / "sitl_replay" / "data" / "sample_nav.tlog"]

needs_kernel = pytest.mark.skipif(
    not reader.kernel_available(), reason="the compiled kernel is not built (no C compiler at install)"
)


@pytest.mark.skipif(shutil.which((sysconfig.get_config_var("CC") or "cc").split()[0]) is None,
                    reason="no C compiler here")
def test_the_kernels_are_built_where_a_compiler_is():
    """With a C compiler, pip install -e . builds both kernels (setup.py, optional=True). Without
    this, a build that failed quietly would only show as skipped kernel tests and a slow replay."""
    from companion.detect import stats

    rebuild = "did not build, or is stale: python setup.py build_ext --inplace (or pip install -v -e .)"
    assert reader.kernel_available(), f"companion/wire/_kernel.c {rebuild}"
    assert stats.KERNEL.available, f"companion/detect/_kernel.c {rebuild}"


@pytest.fixture
def restore_choice():
    prev = reader.kernel_in_use()
    yield
    if reader.kernel_available():
        reader.use_kernel(prev)


def _frames(seed: int) -> list[bytes]:
    """IMU messages and a few others packed by pymavlink as MAVLink 1, 2 and signed 2 frames."""
    rng = np.random.default_rng(seed)
    out = []
    for version, signed in ((1, False), (2, False), (2, True)):
        mav = dialect.MAVLink(None, srcSystem=int(rng.integers(1, 255)), srcComponent=1)
        if signed:
            mav.signing.secret_key = bytes(range(32))
            mav.signing.timestamp = 1
            mav.signing.sign_outgoing = True
        for i in range(12):
            f = [float(np.float32(x)) for x in rng.standard_normal(13)]
            msgs = [
                mav.highres_imu_encode(i * 5000, *f, 0x1FFF, int(rng.integers(0, 2))),
                mav.raw_imu_encode(i * 5000, *rng.integers(-30000, 30000, 9).tolist(), 0, 0),
                mav.scaled_imu_encode(i * 5, *rng.integers(-3000, 3000, 9).tolist(), 0),
                mav.heartbeat_encode(2, 3, 0, 0, 4, 3),
                mav.attitude_encode(i * 5, *f[:6]),
            ]
            for m in msgs:
                out.append(bytes(m.pack(mav, force_mavlink1=(version == 1))))
                mav.seq = (mav.seq + 1) % 256
    return out


FRAMES = _frames(1)
STREAM = b"".join(FRAMES)
TLOG = b"".join((1_000_000 + 997 * i).to_bytes(8, "big") + f for i, f in enumerate(FRAMES))


def _padded(data: bytes) -> np.ndarray:
    buf = np.zeros(len(data) + reader._PAD, dtype=np.uint8)
    buf[: len(data)] = np.frombuffer(data, dtype=np.uint8)
    return buf


def _assert_same_scan(a, b) -> None:
    for name in ("start", "table_index", "payload_len", "header_len", "frame_len", "signed",
                 "foot_start", "foot_end"):  # fmt: skip
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype, name
        assert np.array_equal(x, y), name
    assert (a.resume, a.crc_failures) == (b.resume, b.crc_failures)


def _damage(data: bytes, flips, cut: int, garbage: bytes, at: int) -> bytes:
    out = bytearray(data[:cut])
    for pos, bit in flips:
        if pos < len(out):
            out[pos] ^= 1 << bit
    at = min(at, len(out))
    return bytes(out[:at]) + garbage + bytes(out[at:])


# Garbage rich in magic bytes and plausible headers, so that many candidates reach the CRC.
MAGICS_AND_IDS = [0xFD, 0xFE, 0xFF, 0x00, 0x01, 0x3F, 0x69, 0x1B, 0x4B]
GARBAGE = st.lists(st.sampled_from(MAGICS_AND_IDS) | st.integers(0, 255), max_size=60).map(bytes)


@needs_kernel
@settings(max_examples=300, deadline=None)
@given(
    tlog=st.booleans(),
    flips=st.lists(st.tuples(st.integers(0, len(TLOG)), st.integers(0, 7)), max_size=12),
    cut=st.integers(0, len(TLOG)),
    garbage=GARBAGE,
    at=st.integers(0, len(TLOG)),
    final=st.booleans(),
    start_min=st.integers(-20, 400),
    last_end=st.integers(-20, 600),
)
def test_scan_equals_the_numpy_reference_on_damaged_input(tlog, flips, cut, garbage, at, final, start_min,
                                                          last_end):
    data = _damage(TLOG if tlog else STREAM, flips, cut, garbage, at)
    stamp = 8 if tlog else 0
    buf = _padded(data)
    args = (len(data), start_min, stamp, last_end, final, stamp)
    _assert_same_scan(reader._scan_kernel(buf, *args), reader._scan_numpy(buf, *args))


def _collect(chunks, kernel: bool, stream: bool = False) -> list:
    """Everything a parse yields, batch by batch, with the kernel on or off."""
    reader.use_kernel(kernel)
    out = []
    if stream:
        parser = StreamParser()
        batches = [parser.feed(c, arrival_usec=i) for i, c in enumerate(chunks)]
    else:
        data, chunk = chunks
        batches = read_tlog(io.BytesIO(data), chunk_bytes=chunk)
    for b in batches:
        c = b.counters
        decoded = {name: (b.decode(name).dtype, b.decode(name).tobytes()) for name in b.message_names()}
        out.append((b.pos.tolist(), b.log_time_usec.tolist(), b.msg_id.tolist(), b.seq.tolist(),
                    b.sysid.tolist(), b.compid.tolist(), b.frame_len.tolist(), b.signed.tolist(),
                    c.frames, c.crc_failures, c.bytes_skipped, c.signed_frames, c.bytes_total, decoded))
    return out


@needs_kernel
@pytest.mark.parametrize("path", REAL_LOGS, ids=lambda p: p.name)
@pytest.mark.parametrize("chunk", [4093, 1 << 16, 8 << 20])
def test_real_logs_read_the_same(restore_choice, path, chunk):
    data = path.read_bytes()[: 3 << 20]
    ref = _collect((data, chunk), kernel=False)
    assert sum(len(b[0]) for b in ref) > 1000
    assert _collect((data, chunk), kernel=True) == ref


@needs_kernel
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    flips=st.lists(st.tuples(st.integers(0, 40_000), st.integers(0, 7)), max_size=30),
    cut=st.integers(0, 40_000),
    garbage=GARBAGE,
    at=st.integers(0, 40_000),
    chunk=st.integers(300, 9000),
)
def test_damaged_real_log_reads_the_same_in_any_chunking(restore_choice, flips, cut, garbage, at, chunk):
    data = _damage(REAL_LOGS[0].read_bytes()[:40_000], flips, cut, garbage, at)
    assert _collect((data, chunk), kernel=True) == _collect((data, chunk), kernel=False)


@needs_kernel
@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(cuts=st.lists(st.integers(0, len(STREAM)), max_size=30),
       flips=st.lists(st.tuples(st.integers(0, len(STREAM)), st.integers(0, 7)), max_size=8),
       garbage=GARBAGE, at=st.integers(0, len(STREAM)))  # fmt: skip
def test_stream_parser_gives_the_same_frames(restore_choice, cuts, flips, garbage, at):
    data = _damage(STREAM, flips, len(STREAM), garbage, at)
    edges = sorted({min(c, len(data)) for c in cuts} | {0, len(data)})
    chunks = [data[a:b] for a, b in itertools.pairwise(edges)]
    got = _collect(chunks, kernel=True, stream=True)
    assert got == _collect(chunks, kernel=False, stream=True)
    if not flips and not garbage and len(chunks) == 1:  # clean: every frame, signed ones too
        assert sum(len(b[0]) for b in got) == len(FRAMES)
        assert sum(b[11] for b in got) == len(FRAMES) // 3


@needs_kernel
def test_imu_values_decode_as_pymavlink_does(restore_choice):
    reader.use_kernel(True)
    (batch,) = [b for b in read_tlog(io.BytesIO(TLOG)) if len(b)]
    ref = [dialect.MAVLink(None).parse_buffer(f)[0] for f in FRAMES]
    for name in ("HIGHRES_IMU", "RAW_IMU", "SCALED_IMU"):
        rows = batch.decode(name)
        msgs = [m for m in ref if m.get_type() == name]
        assert len(rows) == len(msgs) == 36
        for field in layout(name).dtype.names:
            want = np.array([getattr(m, field) for m in msgs], dtype=np.float64)
            np.testing.assert_allclose(rows[field].astype(np.float64), want, rtol=1e-7, atol=0)


@needs_kernel
@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=300), st.integers(0, 255))
def test_crc_equals_pymavlink(data, extra):
    ref = mavutil.mavlink.x25crc(data)
    ref.accumulate(bytes([extra]))
    assert reader._K.module.crc(data, extra) == ref.crc


@needs_kernel
def test_out_of_bounds_requests_are_refused():
    k = reader._K.module
    buf = _padded(TLOG[:1000])
    with pytest.raises(ValueError):
        k.scan(buf, len(buf) + 1, 0, 0, True, 8)
    with pytest.raises(ValueError):
        k.scan(buf, 100, -1, 0, True, 8)
    res = reader._scan_kernel(buf, 1000, 0, 8, 0, True, 8)
    full = layout(int(TABLES.msg_id[res.table_index[0]])).full_len
    out = np.empty(1, dtype=reader.decoded_dtype(int(TABLES.msg_id[res.table_index[0]])))
    starts = res.start.copy()
    starts[0] = len(buf)  # a start past the end of the buffer
    with pytest.raises(ValueError):
        k.decode(buf, res.table_index[:1], int(res.table_index[0]), starts[:1], res.header_len[:1],
                 res.payload_len[:1], 8, 0, 0, full, out)
    with pytest.raises(ValueError):  # more output rows than frames of that message
        k.decode(buf, res.table_index[:1], int(res.table_index[0]), res.start[:1], res.header_len[:1],
                 res.payload_len[:1], 8, 0, 0, full, np.empty(2, dtype=out.dtype))


def test_the_reference_is_selectable_and_the_fallback_works(restore_choice, monkeypatch):
    env = {**os.environ, "COMPANION_KERNEL": "numpy"}
    code = "from companion.wire import reader; print(reader.kernel_in_use())"
    got = subprocess.run([sys.executable, "-c", code], env=env, cwd=ROOT, capture_output=True, text=True)
    assert got.stdout.strip() == "False", got.stderr
    # Without the kernel (an install without a compiler) the numpy path parses and decodes alone.
    monkeypatch.setattr(reader._K, "module", None)
    monkeypatch.setattr(reader._K, "on", False)
    with pytest.raises(RuntimeError):
        reader.use_kernel(True)
    (batch,) = [b for b in read_tlog(io.BytesIO(TLOG)) if len(b)]
    assert len(batch) == len(FRAMES) and len(batch.decode("HIGHRES_IMU")) == 36


@needs_kernel
@pytest.mark.parametrize("tlog", [True, False])
def test_a_buffer_cut_after_any_frame_resumes_at_the_same_byte(tlog):
    """A parse that will get more bytes stops at the first candidate it cannot decide yet; a
    magic byte inside the last frame's tail (its payload or CRC) is one of those."""
    data, stamp = (TLOG, 8) if tlog else (STREAM, 0)
    ends = np.cumsum([len(f) + stamp for f in FRAMES])
    buf = _padded(data)
    resumed_inside = 0
    for n in ends.tolist():
        args = (n, 0, stamp, 0, False, stamp)
        ref = reader._scan_numpy(buf, *args)
        _assert_same_scan(reader._scan_kernel(buf, *args), ref)
        resumed_inside += ref.resume < n
    assert resumed_inside > 0  # the case is met in this data


@needs_kernel
@pytest.mark.parametrize("final", [True, False])
def test_overlapping_footprints_keep_the_first_frame(final):
    """Frame B whose tlog stamp overlaps frame A by k bytes is taken only when k == 0 (a stream
    parser would have consumed those bytes as part of A)."""
    a, b = FRAMES[0], FRAMES[1]
    for k in range(10):
        data = (7).to_bytes(8, "big") + a + (9).to_bytes(8, "big")[k:] + b + bytes(300)
        buf = _padded(data)
        args = (len(data), 0, 8, 0, final, 8)
        ref = reader._scan_numpy(buf, *args)
        assert ref.start.tolist() == ([8, 16 + len(a)] if k == 0 else [8])
        _assert_same_scan(reader._scan_kernel(buf, *args), ref)
