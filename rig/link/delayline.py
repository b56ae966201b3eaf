"""The link's delay line (DESIGN §4): holds each item for the delay of its direction, in order.

Time is counted in ticks of the rig clock (SIL) or in seconds (gateway); the line does not care.
A delay change applies to items pushed after it; order is kept (an item is never due before one
that started earlier), so a delay decrease makes the queued items due together. An item's delay
may start before its push (``start``, a stamp): one that started before an item already queued
(it overtook it on the way in) is due at its own time, but leaves after it: the line is a FIFO,
so what it carries (E2E alive counters) keeps its order. Optional uniform jitter and loss come
from a seeded generator; a cut-off drops everything pushed while it lasts.

An item is *due* at push time + delay; it *leaves* the line ``lead`` earlier (per item, 0 by
default), for a receiver that holds it until it is due (the drive's set-point queue,
emulator.drive): a late release then costs nothing while it is less than ``lead`` late.
"""

from __future__ import annotations

from collections import deque
from typing import Generic, TypeVar

import numpy as np

T = TypeVar("T")


class DelayLine(Generic[T]):
    """FIFO with per-item due time = push time + delay (+ jitter), never out of order; an item
    leaves its ``lead`` before it is due."""

    def __init__(self, delay: float, jitter: float = 0.0, loss: float = 0.0, seed: int = 0
                 ) -> None:
        self.delay = delay
        self.jitter = jitter
        self.loss = loss
        self._rng = np.random.default_rng(seed)
        self._queue: deque[tuple[float, float, T]] = deque()
        self._last_start = self._last_due = float("-inf")
        self._cut_until = float("-inf")
        self.pushed = self.dropped = 0

    def cut(self, now: float, duration: float) -> None:
        """Drop every item pushed in [now, now + duration)."""
        self._cut_until = now + duration

    def push(self, now: float, item: T, start: float | None = None, lead: float = 0.0
             ) -> float | None:
        """Queue ``item`` arriving at ``now``, its delay counted from ``start`` (default: now),
        to leave ``lead`` before it is due; returns its due time, None when it is dropped (loss,
        or arriving during a cut)."""
        self.pushed += 1
        if now < self._cut_until or (self.loss > 0 and self._rng.random() < self.loss):
            self.dropped += 1
            return None
        extra = self._rng.uniform(0.0, self.jitter) if self.jitter > 0 else 0.0
        start = now if start is None else start
        due = start + self.delay + extra
        if start >= self._last_start:
            due = max(due, self._last_due)
            self._last_start, self._last_due = start, due
        self._queue.append((due - lead, due, item))
        return due

    def group_end(self, gap: float) -> float | None:
        """Release time of the last item of the head group: items whose release times are less
        than ``gap`` apart from the one before (None when empty)."""
        end = None
        for release, _, _ in self._queue:
            if end is not None and release - end >= gap:
                break
            end = release
        return end

    def pop_due(self, now: float) -> list[T]:
        """Items whose release time has come, oldest first."""
        return [item for _, item in self.pop_released(now)]

    def pop_released(self, now: float) -> list[tuple[float, T]]:
        """(due time, item) of the items whose release time has come, oldest first (an item
        whose release time has come waits for the ones queued before it)."""
        out = []
        while self._queue and self._queue[0][0] <= now:
            _, due, item = self._queue.popleft()
            out.append((due, item))
        return out

    def next_release(self) -> float | None:
        """When the head item leaves the line: its due time - its lead (None when empty)."""
        return self._queue[0][0] if self._queue else None

    def __len__(self) -> int:
        return len(self._queue)
