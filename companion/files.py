"""Reading files that are input like any other (the config, the state file): bounded, never
blocking, regular files only (a FIFO waits for a writer, a link to /dev/zero never ends)."""

from __future__ import annotations

import os
import stat
from pathlib import Path


def read_small_file(path: Path, limit: int) -> bytes:
    """A regular file's bytes, at most limit: opened without blocking (a FIFO would wait for a
    writer), refused unless regular (a link to /dev/zero never ends), refused when larger."""
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise ValueError("not a regular file")
        if st.st_size > limit:
            raise ValueError(f"{st.st_size} bytes, more than {limit}")
        data = os.read(fd, limit + 1)
    finally:
        os.close(fd)
    if len(data) > limit:
        raise ValueError(f"more than {limit} bytes")
    return data
