"""The last valid fix on disk, so a restarted service can republish it (marked restored=True).

Written atomically: a temporary file in the same directory, fsync, os.replace, fsync of the
directory; a missing or corrupt file is a logged warning and no fix, never a crash.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import logging
import os
import tempfile
from pathlib import Path
from typing import Any

from companion.fix import Fix

log = logging.getLogger(__name__)

FORMAT_VERSION = 1


class StateFile:
    """One JSON file holding the last valid fix: {"format": 1, "fix": {...Fix JSON...}}."""

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)

    def save(self, fix: Fix) -> bool:
        """Write fix if it is valid (an invalid one never replaces a good one). True if written;
        an I/O error is logged and False (the service keeps running)."""
        if not fix.valid:
            return False
        doc: dict[str, Any] = {
            "format": FORMAT_VERSION,
            "fix": dataclasses.replace(fix, restored=False).to_dict(),
        }
        data = (json.dumps(doc, allow_nan=False, separators=(",", ":")) + "\n").encode()
        try:
            write_atomic(self.path, data)
        except OSError as exc:
            log.warning("state file %s: cannot write (%s)", self.path, exc)
            return False
        return True

    def load(self) -> Fix | None:
        """The saved fix with restored=True, or None (missing, unreadable or corrupt: a warning)."""
        try:
            text = self.path.read_text(encoding="utf-8")
        except FileNotFoundError:
            log.info("state file %s: none yet", self.path)
            return None
        except (OSError, UnicodeDecodeError) as exc:
            log.warning("state file %s: cannot read (%s); starting without a fix", self.path, exc)
            return None
        try:
            doc = json.loads(text)
            if not isinstance(doc, dict) or doc.get("format") != FORMAT_VERSION:
                raise ValueError(f"not a format {FORMAT_VERSION} state file")
            d = doc["fix"]
            if not isinstance(d, dict):
                raise ValueError("'fix' is not an object")
            fix = Fix.from_dict(d)
            if not isinstance(fix.lat_deg, (int, float)) or not -90 <= fix.lat_deg <= 90:
                raise ValueError(f"lat_deg {fix.lat_deg!r} out of range")
            if not fix.valid:
                raise ValueError("the saved fix is not valid")
        except (ValueError, KeyError, TypeError) as exc:
            log.warning("state file %s: corrupt (%s); starting without a fix", self.path, exc)
            return None
        return dataclasses.replace(fix, restored=True)


def write_atomic(path: Path, data: bytes) -> None:
    """Replace path with data so that a reader (or a crash) sees the old file or the new one,
    never a mix: tempfile in the same directory (same filesystem), fsync, rename, fsync dir."""
    path = Path(path)
    directory = path.parent if str(path.parent) else Path(".")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=directory)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    # The rename itself is durable only once the directory entry is on disk (POSIX).
    with contextlib.suppress(OSError):
        dir_fd = os.open(directory, os.O_RDONLY)
        try:
            os.fsync(dir_fd)
        finally:
            os.close(dir_fd)
