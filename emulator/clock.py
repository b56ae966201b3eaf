"""The rig clock: ticks on absolute deadlines t0 + k·Ts (no drift), lateness measured per tick.

A tick that starts after its deadline is late; it is still served (never skipped), so a stall is
followed by back-to-back catch-up ticks and every tick counter value goes out once. Waiting sleeps
(through a caller-supplied idle function, e.g. a bus receive with timeout) until ``spin_s`` before
the deadline and busy-waits the rest (the process cuts its timer slack to 1 ns at start).
"""

from __future__ import annotations

import array
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class LatenessStats:
    """Tick lateness figures in microseconds and the late-tick count."""

    ticks: int
    late_ticks: int
    p50_us: float
    p99_us: float
    max_us: float

    def as_dict(self) -> dict[str, float]:
        return {"ticks": self.ticks, "late_ticks": self.late_ticks, "p50_us": self.p50_us,
                "p99_us": self.p99_us, "max_us": self.max_us}


def lateness_stats(lateness_s: np.ndarray, late_threshold_s: float) -> LatenessStats:
    """Summarise tick lateness samples [s]."""
    if lateness_s.size == 0:
        return LatenessStats(0, 0, float("nan"), float("nan"), float("nan"))
    us = lateness_s * 1e6
    return LatenessStats(
        ticks=int(us.size),
        late_ticks=int(np.count_nonzero(lateness_s > late_threshold_s)),
        p50_us=float(np.percentile(us, 50)),
        p99_us=float(np.percentile(us, 99)),
        max_us=float(us.max()),
    )


class RigClock:
    """Absolute-deadline periodic clock of period ``period_s``."""

    def __init__(self, period_s: float, late_threshold_s: float, spin_s: float = 2e-4,
                 now: Callable[[], float] = time.perf_counter) -> None:
        self.period_s = period_s
        self.late_threshold_s = late_threshold_s
        self.spin_s = spin_s
        self._now = now
        self.tick = -1
        self.t0: float | None = None
        self.lateness = array.array("d")

    def start(self, delay_s: float | None = None) -> None:
        """Set tick 0's deadline ``delay_s`` (default one period) from now."""
        self.t0 = self._now() + (self.period_s if delay_s is None else delay_s)
        self.tick = -1

    def deadline(self, tick: int) -> float:
        assert self.t0 is not None, "start() the clock first"
        return self.t0 + tick * self.period_s

    def tick_now(self) -> int:
        """The tick whose period holds this moment, the served one at the least (later while it
        catches up after a stall); 0 before the first."""
        if self.tick < 0:
            return 0
        assert self.t0 is not None, "start() the clock first"
        return max(self.tick, int((self._now() - self.t0) / self.period_s))

    def wait(self, idle: Callable[[float], None] | None = None) -> int:
        """Block until the next tick's deadline (calling ``idle(timeout_s)`` meanwhile).

        Returns the tick index. Call ``mark()`` once the tick's first frame is out.
        """
        self.tick += 1
        target = self.deadline(self.tick)
        while True:
            remaining = target - self._now() - self.spin_s
            if remaining <= 0:
                break
            if idle is not None:
                idle(remaining)
            else:
                time.sleep(remaining)
        while self._now() < target:
            pass
        return self.tick

    def mark(self) -> float:
        """Record and return the present tick's lateness: time past its deadline now [s]."""
        late = self._now() - self.deadline(self.tick)
        self.lateness.append(late)
        return late

    def stats(self) -> LatenessStats:
        return lateness_stats(np.frombuffer(self.lateness, dtype=float), self.late_threshold_s)
