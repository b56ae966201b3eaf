"""What the gateway does with a frame heard on the rig bus: python-can ``Listener``s fed by
:class:`RigBusInput`, from the gateway's select loop or, on a bus without a file descriptor, from
a ``can.Notifier``.

:class:`RigBusInput` skips the gateway's own frames coming back (udp_multicast loops them back)
and hands the rest to its sinks: the bus log (rig.records.buslog), :class:`UpLink` (queues the
frame on the return line for ``can/up``) and :class:`RigClockListener` (learns the rig clock's
phase from the SYNCs). Each frame is held from the moment the bus received it (its timestamp,
when plausible), not from when the gateway got round to it.
"""

from __future__ import annotations

import math
import threading
import time
from array import array
from collections import Counter
from collections.abc import Callable, Sequence

import can

from protocol.frames import TICK_STAMP_MODULO, Layout, message, tick_stamp
from rig.link.delayline import DelayLine
from rig.link.echo import EchoTracker
from rig.link.rigclock import TickClock

MAX_QUEUED_S = 0.5  # a receive timestamp older than this is not believed [s]
SYNC = Layout.of(message("SYNC").frame_id)


def arrival_of(frame: can.Message) -> float:
    """When the rig bus received ``frame`` [s, time.perf_counter]: its receive timestamp (wall
    time) moved onto the local clock, or now when it has none or an implausible one."""
    now = time.perf_counter()
    queued_s = time.time() - frame.timestamp if frame.timestamp else 0.0
    return now - queued_s if 0.0 <= queued_s <= MAX_QUEUED_S else now


class RigBusInput(can.Listener):
    """Fans each frame heard on the rig bus out to ``sinks``, except the gateway's own echoes;
    ``on_frame`` is told after each (e.g. to wake the release loop)."""

    def __init__(self, echo: EchoTracker, sinks: Sequence[can.Listener], counts: Counter[str],
                 on_frame: Callable[[], None] | None = None) -> None:
        self.echo, self.sinks, self.counts, self.on_frame = echo, list(sinks), counts, on_frame

    def on_message_received(self, msg: can.Message) -> None:
        if self.echo.is_echo(msg, time.perf_counter()):
            self.counts["echoes_skipped"] += 1
            return
        for sink in self.sinks:
            sink.on_message_received(msg)
        self.counts["rig_frames"] += 1
        if self.on_frame is not None:
            self.on_frame()

    def on_error(self, exc: Exception) -> None:
        self.counts["bus_recv_errors"] += 1


class UpLink(can.Listener):
    """Queues rig-bus frames on the return line (``back``) for ``can/up``, under ``lock``, and
    keeps how long each SYNC was held on its way up (the return delay it had, jitter included)."""

    def __init__(self, back: DelayLine[can.Message], lock: threading.Lock) -> None:
        self.back, self.lock = back, lock
        self._held = array("d", [math.nan]) * TICK_STAMP_MODULO

    def on_message_received(self, msg: can.Message) -> None:
        arrival = arrival_of(msg)
        stamp = tick_stamp(msg) if msg.arbitration_id == SYNC.message.frame_id else None
        with self.lock:
            release = self.back.push(arrival, msg)
            if stamp is not None:
                self._held[stamp] = math.nan if release is None else release - arrival

    def held_s(self, stamp: int) -> float:
        """How long the SYNC whose low 16 bits are ``stamp`` was held on its way up [s]; the
        return delay when that is not known (not heard, or dropped)."""
        held = self._held[stamp % TICK_STAMP_MODULO]
        return self.back.delay if held != held else held


class RigClockListener(can.Listener):
    """Feeds each SYNC heard (full tick count, arrival time) to ``clock``, under ``lock``."""

    def __init__(self, clock: TickClock, lock: threading.Lock) -> None:
        self.clock, self.lock = clock, lock

    def on_message_received(self, msg: can.Message) -> None:
        if msg.arbitration_id != SYNC.message.frame_id or msg.dlc != SYNC.message.length:
            return
        tick = int(SYNC.decode(bytes(msg.data))["Tick"])
        arrival = arrival_of(msg)
        with self.lock:
            self.clock.heard(tick, arrival)
