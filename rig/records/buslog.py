"""The rig bus log (``bus.log``): every frame on the rig bus, in any python-can log format chosen by
the file's suffix (candump ``.log``, ``.asc``, ``.blf``, ``.csv``, ``.trc``), written by the
gateway as a ``can.Listener`` and read back with ``can.LogReader``.

Timestamps are wall time [s] at the rig bus: when a frame was received there (rx), or when the
gateway sent it (tx). A DRIVE_CMD goes on the bus ``link.playout_lead_s`` before it is due,
restamped with its due tick (its SyncTick): a replay applies it at that tick, not when sent.
"""

from __future__ import annotations

import re
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import can
from can.io.canutils import CanutilsLogReader

from protocol import mf4
from protocol.errors import InputError

BUS_LOG = "bus.log"
"""A run folder's bus log unless ``hil run --bus-log NAME`` names another (its suffix is its
format)."""
SUFFIXES = (".log", ".asc", ".blf", ".csv", ".trc", ".mf4")
_FRAME_LINE = re.compile(
    r"\((\d+\.\d+)\) \S+ [0-9A-Fa-f]{3,8}#(?:[0-9A-Fa-f]{2}){0,8}(?: [RT])?\n?")
"""A classic frame as python-can's candump writer puts it: stamp, channel, id#data, direction."""
MF4_HINT = ".mf4 needs the optional asammdf package: pip install 'flexhil[mf4]'"


def check_format(path: str | Path, what: str = "bus log") -> None:
    """InputError unless ``path``'s suffix is a CAN log format this installation reads and
    writes (SUFFIXES; .mf4 only with asammdf, which it then loads: protocol.mf4)."""
    suffix = Path(path).suffix.lower()
    if suffix not in SUFFIXES:
        raise InputError(f"{what} {path}: unknown format; use one of " + ", ".join(SUFFIXES))
    if suffix == ".mf4" and not mf4.enable():
        raise InputError(f"{what} {path}: {MF4_HINT}")


class BusLog(can.Listener):
    """Writes the frames it hears (rx) and those given to :meth:`sent` (tx) to ``path``; safe to
    call from several threads; :meth:`flush` makes what was written readable."""

    def __init__(self, path: str | Path, channel: str) -> None:
        check_format(path)
        try:
            self._writer = can.Logger(str(path))
        except (ValueError, ImportError, OSError) as err:
            raise InputError(f"bus log {path}: {err}") from None
        self.channel = channel
        self._lock = threading.Lock()

    def on_message_received(self, msg: can.Message) -> None:
        self._write(msg, msg.timestamp, rx=True)

    def sent(self, frame: can.Message, timestamp: float) -> None:
        """Log ``frame``, sent on the rig bus at wall time ``timestamp`` [s]."""
        self._write(frame, timestamp, rx=False)

    def _write(self, frame: can.Message, timestamp: float, rx: bool) -> None:
        copy = can.Message(timestamp=timestamp, arbitration_id=frame.arbitration_id,
                           data=frame.data, is_extended_id=frame.is_extended_id,
                           channel=self.channel, is_rx=rx, check=False)
        with self._lock:
            self._writer.on_message_received(copy)

    def flush(self) -> None:
        file = getattr(self._writer, "file", None)
        if file is not None:
            with self._lock:
                file.flush()

    def stop(self) -> None:
        with self._lock:
            self._writer.stop()


def frames(path: str | Path, skipped: list[int] | None = None) -> Iterator[can.Message]:
    """The frames of a python-can log, in order. A candump ``.log`` is read line by line: a line
    that is no frame (cut mid-line by a killed process, garbage) is skipped and its number
    appended to ``skipped``; another format ends at its first damaged record. Raises InputError
    for a file that is no such log."""
    check_format(path, "CAN log")
    if Path(path).suffix.lower() == ".log":
        yield from _candump(Path(path), [] if skipped is None else skipped)
        return
    # an .asc file holds offsets from its start: read them back as wall time, like the others
    absolute = {"relative_timestamp": False} if Path(path).suffix.lower() == ".asc" else {}
    try:
        reader = can.LogReader(str(path), **absolute)
    except (ValueError, OSError) as err:
        raise InputError(f"{path}: not a readable CAN log ({err})") from None
    with reader:
        try:
            yield from reader
        except (ValueError, IndexError, UnicodeDecodeError, OSError):
            return  # a damaged or cut record


class _Lines:
    """The lines of a text file as one iterator that readers take turns on, counting them."""

    def __init__(self, fh: Any) -> None:
        self._it, self.read = iter(fh), 0

    def __iter__(self) -> _Lines:
        return self

    def __next__(self) -> str:
        line = next(self._it)
        self.read += 1
        return line

    def close(self) -> None:
        """A reader closes its file when done: the file is the caller's to close."""


def _candump(path: Path, skipped: list[int]) -> Iterator[can.Message]:
    """python-can's candump reader, started again after each line it cannot parse."""
    with path.open(errors="replace") as fh:
        lines = _Lines(fh)
        while True:
            try:
                yield from CanutilsLogReader(lines)  # type: ignore[arg-type]
                return
            except (ValueError, IndexError):
                skipped.append(lines.read)


def count_frames(path: str | Path, t0_wall: float, t1_wall: float) -> int:
    """Frames of the log stamped within [t0, t1] (wall clock [s]); 0 without a log. The gateway
    logs from its start to its stop, a scenario is the part in between. A candump log is counted
    from its stamps alone (:func:`candump_stamps`, ~5x faster than building every Message)."""
    path = Path(path)
    if not path.is_file():
        return 0
    stamps = candump_stamps(path) if path.suffix.lower() == ".log" else (
        frame.timestamp for frame in frames(path))
    return sum(t0_wall <= stamp <= t1_wall for stamp in stamps)


def candump_stamps(path: Path) -> Iterator[float]:
    """The stamp [s] of each frame of a candump log, as :func:`frames` reads them: a line in the
    shape the gateway writes is taken at sight, any other is left to python-can's reader."""
    with path.open(errors="replace") as fh:
        for line in fh:
            plain = _FRAME_LINE.fullmatch(line)
            if plain:
                yield float(plain[1])
                continue
            try:
                yield from (frame.timestamp for frame in CanutilsLogReader(_Lines([line])))  # type: ignore[arg-type]
            except (ValueError, IndexError):
                continue
