"""What the gateway does with a frame heard on the rig bus: python-can ``Listener``s fed by
:class:`RigBusInput`, from the gateway's select loop or, on a bus without a file descriptor, from
a ``can.Notifier``.

:class:`RigBusInput` skips the gateway's own frames coming back (udp_multicast loops them back)
and hands the rest to its sinks: the bus log (rig.records.buslog), :class:`UpLink` (queues the
frame on the return line for ``can/up``) and :class:`RigClockListener` (learns the rig clock's
phase from the SYNCs). Each frame is held from the moment the bus received it (its timestamp,
when plausible), not from when the gateway got round to it, and keyed for its draws of loss and
jitter (rig.link.delayline) by its id and its tick: a SYNC's own, any other frame's the newest
SYNC's (the emulator sends a tick's frames after its SYNC).
"""

from __future__ import annotations

import threading
import time
from collections import Counter
from collections.abc import Callable, Sequence

import can

from protocol.frames import Layout, message
from rig.link.delayline import DelayLine
from rig.link.echo import EchoTracker
from rig.link.playout import SyncHolds
from rig.link.rigclock import TickClock

MAX_QUEUED_S = 0.5  # a receive timestamp older than this is not believed [s]
SYNC = Layout.of(message("SYNC").frame_id)


def arrival_of(frame: can.Message) -> float:
    """When the rig bus received ``frame`` [s, time.perf_counter]: its receive timestamp (wall
    time) moved onto the local clock, or now when it has none or an implausible one."""
    now = time.perf_counter()
    queued_s = time.time() - frame.timestamp if frame.timestamp else 0.0
    return now - queued_s if 0.0 <= queued_s <= MAX_QUEUED_S else now


def sync_tick(frame: can.Message) -> int | None:
    """The tick (full count) of a SYNC frame; None for any other frame (or a wrong length)."""
    if frame.arbitration_id != SYNC.message.frame_id or frame.dlc != SYNC.message.length:
        return None
    return int(SYNC.decode(bytes(frame.data))["Tick"])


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
    """Queues rig-bus frames on the return line (``back``) for ``can/up``, under ``lock``, keyed
    by their ticks on ``clock`` (none given: keyed by their push count), and keeps how long each
    SYNC was held on its way up (the return delay it had, jitter included)."""

    def __init__(self, back: DelayLine[can.Message], lock: threading.Lock,
                 clock: TickClock | None = None) -> None:
        self.back, self.lock, self.clock = back, lock, clock
        self.holds = SyncHolds()

    def on_message_received(self, msg: can.Message) -> None:
        arrival = arrival_of(msg)
        tick = sync_tick(msg)
        with self.lock:
            frame_tick = tick if tick is not None or self.clock is None else self.clock.newest
            key = None if frame_tick is None else (msg.arbitration_id, frame_tick)
            release = self.back.push(arrival, msg, key=key)
            if tick is not None:
                self.holds.record(tick, None if release is None else release - arrival)

    def held_s(self, stamp: int) -> float:
        """How long the SYNC whose low 16 bits are ``stamp`` was held on its way up [s]; the
        return delay when that is not known (not heard, or dropped)."""
        return self.holds.held_s(stamp, self.back.delay)


class RigClockListener(can.Listener):
    """Feeds each SYNC heard (full tick count, arrival time) to ``clock``, under ``lock``."""

    def __init__(self, clock: TickClock, lock: threading.Lock) -> None:
        self.clock, self.lock = clock, lock

    def on_message_received(self, msg: can.Message) -> None:
        tick = sync_tick(msg)
        if tick is None:
            return
        arrival = arrival_of(msg)
        with self.lock:
            self.clock.heard(tick, arrival)
