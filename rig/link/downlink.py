"""The forward direction of the link (DESIGN §4): CAN samples from ``can/down`` put back in order
and queued on the forward line for the rig bus, timed and restamped as a playout buffer.

A DRIVE_CMD's forward delay counts from the deadline of the tick it answers (its SyncTick) plus
the return delay that tick's SYNC had (``link.release_from = "stamp"``), unless it comes later
than ``link.stamp_max_age_s``; any other frame (a heartbeat) rides with the last command. Once the
rig clock is known, every frame leaves ``link.playout_lead_s`` before it is due (a FIFO: one that
did not would hold back the commands after it) and a DRIVE_CMD is restamped with the tick it is
due at, so the drive holds it until then (emulator.drive.SetPointQueue). The timing rules are
rig.link.playout's, which SIL shares; a frame's draws of loss and jitter are keyed by its id and
the tick it answers (any other frame: the last command's).
"""

from __future__ import annotations

import math
import threading
import time
from collections import Counter
from collections.abc import Callable
from typing import Any

import can

from protocol.frames import TICK_STAMP_MODULO, restamp, tick_stamp
from protocol.link import SequenceTracker, decode_batch
from protocol.timing import TS_S
from rig.link.delayline import DelayLine, FrameKey
from rig.link.listeners import UpLink
from rig.link.playout import command_start
from rig.link.rigclock import TickClock
from rig.link.stats import RecentSamples


class DownLink:
    """Takes ``can/down`` samples (:meth:`on_sample`, a Zenoh callback) onto ``forward``; every
    other method is called under ``lock``, which it shares with the gateway."""

    def __init__(self, link_cfg: dict[str, Any], forward: DelayLine[can.Message],
                 rig_clock: TickClock, uplink: UpLink, lock: threading.Lock,
                 counts: Counter[str], wake: Callable[[], None]) -> None:
        self.forward, self.rig_clock, self.uplink = forward, rig_clock, uplink
        self.lock, self.counts, self.wake = lock, counts, wake
        self.lead_s = link_cfg["playout_lead_s"]
        self.stamped = link_cfg["release_from"] == "stamp"
        self.sequence = SequenceTracker[list[can.Message]]()
        self.latency_s = RecentSamples()  # can/down one-way, source wall clock to here
        self.answer_lag_s = RecentSamples()  # command arrival - when it was due to start
        self.round_trip_s = RecentSamples()  # due tick - answered tick
        self._last_stamped_start = -math.inf
        self._last_tick: int | None = None  # the tick the last DRIVE_CMD answered (full count)

    def on_sample(self, sample: Any) -> None:
        """One ``can/down`` sample: back in sequence, its frames queued (Zenoh's thread)."""
        now, wall = time.perf_counter(), time.time()
        try:
            batch = decode_batch(sample.payload.to_bytes())
        except ValueError:
            self.counts["bad_samples"] += 1
            return
        self.latency_s.append(wall - batch.t_src)
        with self.lock:
            self.counts["down_samples"] += 1
            was_idle = len(self.forward) == 0
            for frames in self.sequence.push(batch.seq, batch.frames, now):
                self.push(frames, now)
        if was_idle or self.sequence.holding:
            self.wake()

    def expire(self, now: float) -> None:
        """Give up waiting for missing samples whose hold is over; queue what they held."""
        for frames in self.sequence.expire(now):
            self.push(frames, now)

    def next_due(self, now: float) -> float | None:
        """When to look at the held samples again (None: none held)."""
        return now + self.sequence.hold_s / 2 if self.sequence.holding else None

    def push(self, frames: list[can.Message], now: float) -> None:
        """Queue frames from can/down arriving at ``now`` [s] (see the module docstring)."""
        clock_known = self.rig_clock.tick_at(now) is not None
        lead = self.lead_s if clock_known else 0.0
        for frame in frames:
            stamp = tick_stamp(frame)
            key = self._key(frame, stamp)
            due = self.forward.push(now, frame, start=self._start(stamp, now), lead=lead, key=key)
            if due is not None and clock_known:
                self._restamp(frame, due)
        self.counts["down_frames"] += len(frames)

    def _restamp(self, frame: can.Message, due: float) -> None:
        """Stamp a DRIVE_CMD with the tick it is due at (the first whose deadline is at or after
        ``due`` [s]): the drive holds it until then, though it leaves ``lead_s`` earlier."""
        due_tick = self.rig_clock.tick_at(due)
        answered = None if due_tick is None else restamp(frame, due_tick)
        if answered is not None:
            self.round_trip_s.append(((due_tick - answered) % TICK_STAMP_MODULO) * TS_S)
            self.counts["restamped"] += 1

    def _key(self, frame: can.Message, stamp: int | None) -> FrameKey | None:
        """The key of ``frame``'s draws: (id, the tick it answers) for a DRIVE_CMD, (id, the
        last command's) for any other; None before the first command."""
        if stamp is not None:
            self._last_tick = self.rig_clock.full_tick(stamp)
        return None if self._last_tick is None else (frame.arbitration_id, self._last_tick)

    def _start(self, stamp: int | None, now: float) -> float:
        """When the forward delay of a frame stamped ``stamp`` (None: not a DRIVE_CMD) starts
        (``now`` at the latest): a DRIVE_CMD's at the deadline of the tick it answers plus that
        SYNC's return delay plus RELEASE_AFTER_DEADLINE_S (rig.link.playout.command_start), when
        that tick is recent; any other frame at the last command's, so it does not hold back the
        commands after it. Else at its arrival."""
        if not self.stamped:
            return now
        if stamp is None:
            recent = now - self._last_stamped_start <= self.rig_clock.max_age_s
            return self._last_stamped_start if recent else now
        deadline = self.rig_clock.deadline_of(stamp, now)
        if deadline is None:
            self.counts["timed_from_arrival"] += 1
            return now
        start = command_start(deadline, self.uplink.held_s(stamp), now)
        self._last_stamped_start = start
        self.answer_lag_s.append(now - start)
        self.counts["timed_from_stamp"] += 1
        return start
