"""The rig bus log (``bus.log``): every frame on the rig bus, in any python-can log format chosen by
the file's suffix (candump ``.log``, ``.asc``, ``.blf``, ``.csv``, ``.trc``), written by the
gateway as a ``can.Listener`` and read back with ``can.LogReader``.

Timestamps are wall time [s] at the rig bus: when a frame was received there (rx), or when the
gateway sent it (tx). A DRIVE_CMD goes on the bus ``link.playout_lead_s`` before it is due,
restamped with its due tick (its SyncTick): a replay applies it at that tick, not when sent.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from pathlib import Path

import can

from protocol.errors import InputError

SUFFIXES = (".log", ".asc", ".blf", ".csv", ".trc")


class BusLog(can.Listener):
    """Writes the frames it hears (rx) and those given to :meth:`sent` (tx) to ``path``; safe to
    call from several threads; :meth:`flush` makes what was written readable."""

    def __init__(self, path: str | Path, channel: str) -> None:
        if Path(path).suffix.lower() not in SUFFIXES:
            raise InputError(f"bus log {path}: unknown format; use one of " + ", ".join(SUFFIXES))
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


def frames(path: str | Path) -> Iterator[can.Message]:
    """The frames of a python-can log, in order; a log cut short (a process killed while it
    wrote) ends at its last whole frame. Raises InputError for a file that is no such log."""
    try:
        reader = can.LogReader(str(path))
    except (ValueError, OSError) as err:
        raise InputError(f"{path}: not a readable CAN log ({err})") from None
    with reader:
        try:
            yield from reader
        except (ValueError, IndexError, UnicodeDecodeError):
            return  # a cut last line


def count_frames(path: str | Path, t0_wall: float, t1_wall: float) -> int:
    """Frames of the log stamped within [t0, t1] (wall clock [s]); 0 without a log. The gateway
    logs from its start to its stop, a scenario is the part in between."""
    if not Path(path).is_file():
        return 0
    return sum(t0_wall <= frame.timestamp <= t1_wall for frame in frames(path))
