"""What the gateway does with rig-bus frames (rig.link.listeners): echoes skipped, the rest fanned
out, queued for can/up with their receive time, SYNCs feeding the rig clock and timing the
commands that answer them.

Receive times are wall-clock stamps moved onto the local clock: a test reads both clocks just
before and just after, and the result must lie within what those readings allow, so a host
stall in between widens the window instead of failing the test (no bound on elapsed time)."""

from __future__ import annotations

import threading
import time
from collections import Counter

import can

from protocol.frames import FrameEncoder
from rig.link.delayline import DelayLine
from rig.link.echo import EchoTracker
from rig.link.listeners import MAX_QUEUED_S, RigBusInput, RigClockListener, UpLink, arrival_of
from rig.link.rigclock import TickClock

TS = 0.002


def sync(tick: int, enc: FrameEncoder, age_s: float = 0.0) -> can.Message:
    frame = enc.encode("SYNC", Tick=tick)
    frame.timestamp = time.time() - age_s
    return frame


def clocks() -> tuple[float, float]:
    """(time.perf_counter(), time.time()), read in the order arrival_of reads them."""
    return time.perf_counter(), time.time()


def local_window(stamp: float, before: tuple[float, float], after: tuple[float, float]
                 ) -> tuple[float, float]:
    """Where on time.perf_counter the wall time ``stamp`` lands when moved between the
    ``before`` and ``after`` readings of clocks(): (now - (wall now - stamp)) with now and
    wall now each read between them."""
    (p0, w0), (p1, w1) = before, after
    return p0 - (w1 - stamp), p1 - (w0 - stamp)


def test_frames_are_held_from_when_the_bus_received_them():
    before = clocks()
    frame = sync(1, FrameEncoder(), age_s=0.1)
    arrival = arrival_of(frame)
    after = clocks()
    low, high = local_window(frame.timestamp, before, after)
    stalled = after[1] - frame.timestamp > MAX_QUEUED_S  # a stall made the stamp implausible
    assert low <= arrival <= high or (stalled and before[0] <= arrival <= after[0]), \
        (arrival, low, high)
    frame.timestamp = time.time() - 3.0  # implausibly old: taken as now
    before = clocks()
    arrival = arrival_of(frame)
    assert before[0] <= arrival <= time.perf_counter()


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
    """SYNCs 100-109 stamped 2 ms apart, each received up to 5 ms late, the one of tick 103 on
    time: the phase (local time of tick 0's deadline) is the on-time SYNC's, not the newest's
    nor an average."""
    clock, enc = TickClock(TS, max_age_s=1.0), FrameEncoder()
    listener = RigClockListener(clock, threading.Lock())
    listener.on_message_received(enc.encode("HEARTBEAT_GATEWAY", NodeState=1))
    assert clock.newest is None, "only SYNCs count"
    late_s = dict(zip(range(100, 110), (4e-3, 1e-3, 3e-3, 0.0, 2e-3, 5e-3, 1e-3, 3e-3, 2e-3,
                                        4e-3), strict=True))
    before = clocks()
    tick0 = before[1] - 0.05 - 109 * TS  # wall time of tick 0's deadline: 109's was 50 ms ago
    for tick, late in late_s.items():
        frame = enc.encode("SYNC", Tick=tick)
        frame.timestamp = tick0 + tick * TS + late
        listener.on_message_received(frame)
    after = clocks()
    assert clock.newest == 109
    low, high = local_window(tick0, before, after)
    if after[1] - (tick0 + 100 * TS) > MAX_QUEUED_S:  # a stall: a stamp taken as now
        high = after[0] - 100 * TS
    assert low <= clock.phase_s <= high, (clock.phase_s, low, high)
    deadline_109 = clock.phase_s + 109 * TS
    assert [clock.tick_at(deadline_109 + d * TS) for d in (-0.5, 0.0, 0.5)] == [109, 109, 110]
