"""What the gateway does with rig-bus frames (rig.link.listeners): echoes skipped, the rest fanned
out, queued for can/up with their receive time, SYNCs feeding the rig clock and timing the
commands that answer them."""

from __future__ import annotations

import threading
import time
from collections import Counter

import can
import pytest

from protocol.frames import FrameEncoder
from rig.link.delayline import DelayLine
from rig.link.echo import EchoTracker
from rig.link.listeners import RigBusInput, RigClockListener, UpLink, arrival_of
from rig.link.rigclock import TickClock

TS = 0.002


def sync(tick: int, enc: FrameEncoder, age_s: float = 0.0) -> can.Message:
    frame = enc.encode("SYNC", Tick=tick)
    frame.timestamp = time.time() - age_s
    return frame


def test_frames_are_held_from_when_the_bus_received_them():
    frame = sync(1, FrameEncoder(), age_s=0.1)
    assert arrival_of(frame) == pytest.approx(time.perf_counter() - 0.1, abs=5e-3)
    frame.timestamp = time.time() - 3.0  # implausibly old: taken as now
    assert arrival_of(frame) == pytest.approx(time.perf_counter(), abs=5e-3)


def test_echoes_are_skipped_and_every_other_frame_reaches_every_sink():
    enc, echo, counts = FrameEncoder(), EchoTracker(loops_back=True), Counter()
    seen: list[tuple[str, int]] = []

    class Sink(can.Listener):
        def __init__(self, name: str) -> None:
            self.name = name

        def on_message_received(self, msg: can.Message) -> None:
            seen.append((self.name, msg.arbitration_id))

    woken = []
    rig_bus = RigBusInput(echo, [Sink("a"), Sink("b")], counts, on_frame=lambda: woken.append(1))
    ours = enc.encode("HEARTBEAT_GATEWAY", NodeState=1)
    echo.record(ours, time.perf_counter())
    rig_bus.on_message_received(ours)
    rig_bus.on_message_received(sync(5, enc))
    assert seen == [("a", 0x80), ("b", 0x80)]
    assert counts == Counter(echoes_skipped=1, rig_frames=1) and woken == [1]


def test_a_sync_s_hold_on_the_way_up_is_kept_as_drawn_with_jitter():
    back: DelayLine[can.Message] = DelayLine(0.05, jitter=0.01, seed=3)
    uplink, enc = UpLink(back, threading.Lock()), FrameEncoder()
    for tick in range(65534, 65540):  # across the 16-bit wrap of the stamps
        uplink.on_message_received(sync(tick, enc))
    held = [uplink.held_s(t & 0xFFFF) for t in range(65534, 65540)]
    assert all(0.05 <= h <= 0.06 for h in held) and len(set(held)) > 1, held
    assert len(back) == 6
    assert uplink.held_s(1234) == 0.05, "a SYNC not heard: the return delay"


def test_syncs_teach_the_rig_clock_its_phase():
    clock, enc = TickClock(TS, max_age_s=1.0), FrameEncoder()
    listener = RigClockListener(clock, threading.Lock())
    listener.on_message_received(enc.encode("HEARTBEAT_GATEWAY", NodeState=1))
    assert clock.newest is None, "only SYNCs count"
    for tick in range(100, 110):
        listener.on_message_received(sync(tick, enc))
    assert clock.newest == 109
    assert clock.tick_at(time.perf_counter()) in range(109, 112)
