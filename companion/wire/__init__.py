"""The project's own vectorised MAVLink codec: frame encoding and tlog/stream parsing.

frames: layouts, X.25 CRC, encode_tlog/encode_frames; reader: read_tlog, scan_tlog, StreamParser.
"""

from companion.wire.frames import (
    Layout,
    Stream,
    WireError,
    encode_frames,
    encode_tlog,
    frame_bytes,
    layout,
    x25_crc,
)
from companion.wire.reader import (
    Batch,
    Counters,
    StreamParser,
    TlogError,
    decoded_dtype,
    read_tlog,
    read_tlog_ahead,
    scan_tlog,
)

__all__ = [
    "Batch",
    "Counters",
    "Layout",
    "Stream",
    "StreamParser",
    "TlogError",
    "WireError",
    "decoded_dtype",
    "encode_frames",
    "encode_tlog",
    "frame_bytes",
    "layout",
    "read_tlog",
    "read_tlog_ahead",
    "scan_tlog",
    "x25_crc",
]
