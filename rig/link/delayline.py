"""The link's delay line (DESIGN §4): holds each item for the delay of its direction, in order.

Time is counted in seconds, of the gateway's clock or of SIL's rig ticks (rig.link.simlink). A
delay change applies to items pushed after it; order is kept (an item is never due before one
that started earlier), so a delay decrease makes the queued items due together. An item's delay
may start before its push (``start``, a stamp): one that started before an item already queued
(it overtook it on the way in) is due at its own time, but leaves after it: the line is a FIFO,
so what it carries (E2E alive counters) keeps its order. A cut-off drops everything pushed while
it lasts.

Loss and uniform jitter are drawn per frame from the line's seed and the frame's key, its CAN id
and the rig tick it belongs to (:class:`FrameDraws`), not from a stream: a frame gets the same
draw in the gateway and in SIL, in every run with that seed, whatever else shared the line.

An item is *due* at push time + delay (+ jitter); it *leaves* the line ``lead`` earlier (per
item, 0 by default), for a receiver that holds it until it is due (the drive's set-point queue,
emulator.drive): a late release then costs nothing while it is less than ``lead`` late.
"""

from __future__ import annotations

from collections import deque
from typing import Any, Generic, TypeVar

T = TypeVar("T")
FrameKey = tuple[int, int]
"""What a frame's draws come from: (CAN arbitration id, rig tick, the full count)."""

MASK64 = (1 << 64) - 1
LOW32 = (1 << 32) - 1
GAMMA = 0x9E3779B97F4A7C15  # splitmix64's increment (2^64 / golden ratio)
UNIT = 2.0 ** -32  # a 32-bit integer times this is a float in [0, 1)
KEYLESS_ID = -1  # the id of a frame pushed without a key: keyed by its push count
SAME_START_S = 1e-9  # starts this close are one instant (equal stamps, rounded apart) [s]


def _mix64(z: int) -> int:
    """splitmix64's output for state ``z`` (Steele et al. 2014): ``z`` + GAMMA, scrambled so
    that every output bit depends on every input bit."""
    z = (z + GAMMA) & MASK64
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & MASK64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & MASK64
    return z ^ (z >> 31)


class FrameDraws:
    """Two independent uniforms in [0, 1) per frame key, a pure function of (seed, key): the
    frame's tick picks the value of the splitmix64 sequence of (seed, its CAN id), so one
    frame's draws depend on no other frame's."""

    __slots__ = ("_seed", "_ids")

    def __init__(self, seed: int) -> None:
        self._seed = _mix64(seed & MASK64)
        self._ids: dict[int, int] = {}  # frame id -> its sequence's start (a handful of ids)

    def uniforms(self, frame_id: int, tick: int) -> tuple[float, float]:
        """(loss draw, jitter draw) of the frame ``frame_id`` of rig tick ``tick``: the two
        halves of one 64-bit value."""
        base = self._ids.get(frame_id)
        if base is None:
            base = self._ids[frame_id] = _mix64(self._seed ^ (frame_id & MASK64))
        z = _mix64((base + tick * GAMMA) & MASK64)
        return (z >> 32) * UNIT, (z & LOW32) * UNIT


class DelayLine(Generic[T]):
    """FIFO with per-item due time = push time + delay (+ jitter), never out of order; an item
    leaves its ``lead`` before it is due."""

    def __init__(self, delay: float, jitter: float = 0.0, loss: float = 0.0, seed: int = 0
                 ) -> None:
        self.delay = delay
        self.jitter = jitter
        self.loss = loss
        self.draws = FrameDraws(seed)
        self._queue: deque[tuple[float, float, T]] = deque()
        self._last_start = self._last_due = float("-inf")
        self._cut_until = float("-inf")
        self.pushed = self.dropped = 0

    def cut(self, now: float, duration: float) -> None:
        """Drop every item pushed in [now, now + duration)."""
        self._cut_until = now + duration

    def due(self, now: float, start: float | None = None, key: FrameKey | None = None
            ) -> float | None:
        """When a frame arriving at ``now``, its delay counted from ``start`` (default: now), is
        due: after the delay and its jitter, never before one that started earlier; None when it
        is lost (its loss draw, or arriving during a cut). Its draws come from ``key`` (None: its
        push count). :meth:`push` is this and the queueing."""
        self.pushed += 1
        if now < self._cut_until:
            self.dropped += 1
            return None
        extra = 0.0
        if self.loss > 0 or self.jitter > 0:
            lost, jitter = self.draws.uniforms(*(key or (KEYLESS_ID, self.pushed)))
            if lost < self.loss:
                self.dropped += 1
                return None
            extra = jitter * self.jitter
        if start is None:
            start = now
        due = start + self.delay + extra
        if start >= self._last_start - SAME_START_S:
            if self._last_due > due:  # max(due, last due), without the call
                due = self._last_due
            self._last_start, self._last_due = start, due
        return due

    def push(self, now: float, item: T, start: float | None = None, lead: float = 0.0,
             key: FrameKey | None = None) -> float | None:
        """Queue ``item`` arriving at ``now``, its delay counted from ``start`` (default: now),
        to leave ``lead`` before it is due; returns its due time, None when it is dropped (loss,
        or arriving during a cut). ``key``: see :meth:`due`."""
        due = self.due(now, start, key)
        if due is not None:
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
        """Items whose release time has come, oldest first (as :meth:`pop_released`)."""
        queue, out = self._queue, []
        while queue and queue[0][0] <= now:
            out.append(queue.popleft()[2])
        return out

    def pop_released(self, now: float) -> list[tuple[float, T]]:
        """(due time, item) of the items whose release time has come, oldest first (an item
        whose release time has come waits for the ones queued before it)."""
        queue, out = self._queue, []
        while queue and queue[0][0] <= now:
            _, due, item = queue.popleft()
            out.append((due, item))
        return out

    def next_release(self) -> float | None:
        """When the head item leaves the line: its due time - its lead (None when empty)."""
        return self._queue[0][0] if self._queue else None

    def __len__(self) -> int:
        return len(self._queue)


def link_lines(link_cfg: dict[str, Any]) -> tuple[DelayLine[Any], DelayLine[Any]]:
    """The (forward, return) lines of hil.toml ``[link]``: delays, jitter and loss, drawn from
    ``seed`` forward and ``seed + 1`` on the return, for the gateway and SIL alike."""
    jitter, loss, seed = link_cfg["jitter_s"], link_cfg["loss"], link_cfg["seed"]
    return (DelayLine(link_cfg["forward_delay_s"], jitter, loss, seed),
            DelayLine(link_cfg["return_delay_s"], jitter, loss, seed + 1))
