"""The project's own vectorised MAVLink codec: tlog/stream parsing and frame encoding.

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

__all__ = [
    "Layout",
    "Stream",
    "WireError",
    "encode_frames",
    "encode_tlog",
    "frame_bytes",
    "layout",
    "x25_crc",
]
