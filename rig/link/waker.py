"""A self-pipe that wakes a select() loop from other threads or from signal handlers."""

from __future__ import annotations

import os


class Waker:
    """A self-pipe that wakes the release loop out of select() (from threads or signals)."""

    def __init__(self) -> None:
        self._read, self._write = os.pipe()
        os.set_blocking(self._read, False)
        os.set_blocking(self._write, False)
        self.pending = False
        self._closed = False

    def fileno(self) -> int:
        return self._read

    def wake(self) -> None:
        self.pending = True
        if self._closed:
            return
        try:
            os.write(self._write, b"\0")
        except (BlockingIOError, OSError):
            pass  # already awake (pipe full) or closed

    def drain(self) -> None:
        try:
            while os.read(self._read, 4096):
                pass
        except (BlockingIOError, OSError):
            pass

    def close(self) -> None:
        self._closed = True
        for fd in (self._read, self._write):
            try:
                os.close(fd)
            except OSError:
                pass
