"""The rig clock as the gateway sees it: each tick's deadline in local time, learnt from the SYNCs,
so a command can be timed from the tick it answers and restamped with the tick it is due at.

A DRIVE_CMD carries the SYNC tick it answers (protocol.frames.tick_stamp). With
``link.release_from = "stamp"`` the gateway starts a command's forward delay at that tick's
deadline plus the return delay that SYNC had (rig.link.listeners.UpLink), not at the moment the
command reached the gateway. Like a playout buffer, this keeps the round trip at its configured
value whatever the controller host's scheduling does, as long as the command comes within
``link.stamp_max_age_s``; later ones are timed from their arrival.

The deadlines come from the SYNCs heard on the rig bus: a SYNC is never sent before its deadline,
so the smallest (heard − tick·Ts) of the last few seconds is the rig clock's phase here (plus the
bus latency of the least late tick); a late tick does not move it.
"""

from __future__ import annotations

import math

from protocol.frames import TICK_STAMP_MODULO, stamp_offset
from rig.link.playout import tick_at

PHASE_WINDOW_S = 5.0  # the phase is the minimum over the last one to two windows [s]
RESTART_TICKS = 64  # a SYNC this many ticks behind the newest means the rig clock restarted


class TickClock:
    """The rig clock's tick deadlines in local time, learnt from the SYNCs heard."""

    def __init__(self, ts_s: float, max_age_s: float) -> None:
        self.ts_s, self.max_age_s = ts_s, max_age_s
        self.newest: int | None = None
        self._min_now = self._min_before = math.inf
        self._window_start = -math.inf

    def heard(self, tick: int, t: float) -> None:
        """SYNC ``tick`` (the full count) was received at ``t`` [s]."""
        if self.newest is not None and tick < self.newest - RESTART_TICKS:
            self._min_now = self._min_before = math.inf  # the rig clock restarted
            self.newest = None
        if self.newest is None or tick > self.newest:
            self.newest = tick
        if t - self._window_start > PHASE_WINDOW_S:
            self._min_before, self._min_now, self._window_start = self._min_now, math.inf, t
        self._min_now = min(self._min_now, t - tick * self.ts_s)

    @property
    def phase_s(self) -> float:
        """Local time of tick 0's deadline [s] (inf before the first SYNC)."""
        return min(self._min_now, self._min_before)

    def tick_at(self, t: float) -> int | None:
        """The first tick (full count) whose deadline is at or after local time ``t`` [s]: the
        tick a frame landing at ``t`` is taken at; None before the first SYNC."""
        phase = self.phase_s
        if self.newest is None or phase == math.inf:
            return None
        return tick_at(t, phase, self.ts_s)

    def full_tick(self, stamp: int) -> int:
        """The tick (full count) nearest the newest heard whose low 16 bits are ``stamp``;
        ``stamp`` itself before the first SYNC."""
        newest = self.newest
        return stamp if newest is None else newest + stamp_offset(stamp, newest)

    def deadline_of(self, stamp: int, now: float) -> float | None:
        """Local deadline [s] of the tick whose low 16 bits are ``stamp``, taken as the newest such
        tick heard so far; None when unknown or more than ``max_age_s`` before ``now``."""
        newest = self.newest  # one read: heard() may run in another thread
        if newest is None:
            return None
        tick = newest - ((newest - stamp) % TICK_STAMP_MODULO)
        deadline = self.phase_s + tick * self.ts_s
        return deadline if 0.0 <= now - deadline <= self.max_age_s else None
