"""What a node sends, in order; held and sent as one sample while the node is behind.

On the Zenoh link every ``send`` is one put (a syscall and the gateway's handling of one sample).
A controller that fell behind (received frames wait to be read: the host took its CPU) answers
each waiting tick at once, and one put a step is then the largest part of a step's cost: the
backlog drains slowly. On a bus that can publish several frames as one sample (``send_batch``,
rig.zenoh_bus) the outbox holds the frames while others wait to be read and sends them together
once the node has caught up (or MAX_HELD are held): a caught-up node sends each frame at once,
as before. Any other bus gets each frame as it is sent.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import can

MAX_HELD = 25  # frames: at most 50 ms of one command a tick wait for the backlog's end


class Outbox:
    """Sends ``bus``'s frames (see the module docstring); ``batches`` and ``held_frames`` count
    the samples sent with more than one frame and the frames they carried."""

    def __init__(self, bus: can.BusABC, max_held: int = MAX_HELD) -> None:
        self.bus = bus
        self.max_held = max_held
        self._send_batch: Callable[[Sequence[can.Message]], None] | None = getattr(
            bus, "send_batch", None)
        self._held: list[can.Message] = []
        self.batches = self.held_frames = 0

    def send(self, msg: can.Message) -> None:
        if self._send_batch is None:
            self.bus.send(msg)
            return
        self._held.append(msg)
        if len(self._held) >= self.max_held or not self._behind():
            self.flush()

    def caught_up(self) -> None:
        """Send what is held once nothing waits to be read (call after each frame handled)."""
        if self._held and not self._behind():
            self.flush()

    def flush(self) -> None:
        held, self._held = self._held, []
        if not held or self._send_batch is None:
            return
        if len(held) > 1:
            self.batches += 1
            self.held_frames += len(held)
        self._send_batch(held)

    def _behind(self) -> bool:
        return bool(getattr(self.bus, "queued", 0))
