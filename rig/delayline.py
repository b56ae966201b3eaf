"""The link's delay line (DESIGN §4): holds each item for the delay of its direction, in order.

Time is counted in ticks of the rig clock (SIL) or in seconds (gateway); the line does not care.
A delay change applies to items pushed after it; order is kept (an item is never released before
one pushed earlier), so a delay decrease releases the queued items together. Optional uniform
jitter and loss come from a seeded generator; a cut-off drops everything pushed while it lasts.
"""

from __future__ import annotations

from collections import deque
from typing import Generic, TypeVar

import numpy as np

T = TypeVar("T")


class DelayLine(Generic[T]):
    """FIFO with per-item release time = push time + delay (+ jitter), never out of order."""

    def __init__(self, delay: float, jitter: float = 0.0, loss: float = 0.0, seed: int = 0) -> None:
        self.delay = delay
        self.jitter = jitter
        self.loss = loss
        self._rng = np.random.default_rng(seed)
        self._queue: deque[tuple[float, T]] = deque()
        self._last_release = float("-inf")
        self._cut_until = float("-inf")
        self.pushed = self.dropped = 0

    def cut(self, now: float, duration: float) -> None:
        """Drop every item pushed in [now, now + duration)."""
        self._cut_until = now + duration

    def push(self, now: float, item: T, start: float | None = None) -> float | None:
        """Queue ``item`` arriving at ``now``, its delay counted from ``start`` (default: now);
        returns its release time, None when it is dropped (loss, or arriving during a cut)."""
        self.pushed += 1
        if now < self._cut_until or (self.loss > 0 and self._rng.random() < self.loss):
            self.dropped += 1
            return None
        extra = self._rng.uniform(0.0, self.jitter) if self.jitter > 0 else 0.0
        release = max((now if start is None else start) + self.delay + extra, self._last_release)
        self._last_release = release
        self._queue.append((release, item))
        return release

    def group_end(self, gap: float) -> float | None:
        """Release time of the last item of the head group: items whose release times are less
        than ``gap`` apart from the one before (None when empty)."""
        end = None
        for release, _ in self._queue:
            if end is not None and release - end >= gap:
                break
            end = release
        return end

    def pop_due(self, now: float) -> list[T]:
        """Items whose release time has come, oldest first."""
        out = []
        while self._queue and self._queue[0][0] <= now:
            out.append(self._queue.popleft()[1])
        return out

    def next_release(self) -> float | None:
        return self._queue[0][0] if self._queue else None

    def __len__(self) -> int:
        return len(self._queue)
