"""`[service] record_tlog`: every MAVLink frame the link receives, written as a tlog that
`companion replay` reads (8-byte big-endian microseconds since the Unix epoch, then the frame).

Recording is a diagnostic: an error is logged once, recording stops, the service goes on.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, BinaryIO

log = logging.getLogger(__name__)

FLUSH_PERIOD_S = 1.0  # what a crash or power cut may lose


class TlogRecorder:
    """Appends frames with their arrival stamps to a file truncated by open()."""

    def __init__(
        self, path: str | Path, *, clock: Callable[[], float] = time.monotonic
    ) -> None:
        # strftime codes (UTC) give one file per start: record_tlog = "rec/%Y%m%dT%H%M%SZ.tlog"
        self.path = Path(time.strftime(str(path), time.gmtime()))
        self._clock = clock
        self._file: BinaryIO | None = None
        self._next_flush_s = 0.0
        self.frames = 0
        self.bytes = 0
        self.error: str | None = None

    def open(self) -> None:
        try:
            self._file = open(self.path, "wb")  # noqa: SIM115 - closed by close()
        except OSError as exc:
            self._fail("cannot open", exc)
            return
        self._next_flush_s = self._clock() + FLUSH_PERIOD_S
        log.info("recording every frame received to %s", self.path)

    def write(self, stamps_usec: Sequence[int], frames: Sequence[bytes]) -> None:
        """Frames in arrival order, each with its arrival time (us since the Unix epoch)."""
        if self._file is None or not frames:
            return
        data = b"".join(s.to_bytes(8, "big") + f for s, f in zip(stamps_usec, frames, strict=True))
        try:
            self._file.write(data)
            now = self._clock()
            if now >= self._next_flush_s:
                self._file.flush()
                self._next_flush_s = now + FLUSH_PERIOD_S
        except OSError as exc:
            self._fail("cannot write", exc)
            return
        self.frames += len(frames)
        self.bytes += len(data)

    def _fail(self, what: str, exc: OSError) -> None:
        self.error = f"{what} {self.path}: {exc}"
        log.error("record_tlog: %s; recording stops, the service goes on", self.error)
        self._close_file()

    def _close_file(self) -> None:
        f, self._file = self._file, None
        if f is not None:
            try:
                f.close()  # flushes what is buffered
            except OSError as exc:
                if self.error is None:
                    self.error = f"cannot write {self.path}: {exc}"
                    log.error("record_tlog: %s", self.error)

    def close(self) -> None:
        """Flush and close; safe to call twice."""
        self._close_file()

    @property
    def recording(self) -> bool:
        return self._file is not None

    def status(self) -> dict[str, Any]:
        return {
            "path": str(self.path),
            "recording": self.recording,
            "frames": self.frames,
            "bytes": self.bytes,
            "error": self.error,
        }
