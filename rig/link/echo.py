"""Recognising a node's own frames when the bus loops them back (udp_multicast)."""

from __future__ import annotations

import math
import threading
from collections import deque

import can

ECHO_WINDOW_S = 1.0


class EchoTracker:
    """Recognises the gateway's own frames when the bus loops them back (udp_multicast).

    Each sent frame is remembered by content for ``window_s`` [s]; a received frame matching a
    remembered one is that echo (consumed once). Backends without loop-back remember nothing.
    O(1) per frame: the send times are kept per content, and swept once per window.
    """

    def __init__(self, loops_back: bool, window_s: float = ECHO_WINDOW_S) -> None:
        self.loops_back, self.window_s = loops_back, window_s
        self._sent: dict[tuple[int, bytes, bool], deque[float]] = {}
        self._swept = -math.inf
        self._lock = threading.Lock()

    @staticmethod
    def _key(frame: can.Message) -> tuple[int, bytes, bool]:
        return frame.arbitration_id, bytes(frame.data), frame.is_extended_id

    def record(self, frame: can.Message, now: float) -> None:
        """Remember ``frame``, about to be sent at ``now`` [s] (call before sending)."""
        if self.loops_back:
            with self._lock:
                self._sent.setdefault(self._key(frame), deque()).append(now)

    def is_echo(self, frame: can.Message, now: float) -> bool:
        """True (and forgotten) when ``frame`` is one of ours coming back."""
        if not self.loops_back:
            return False
        oldest = now - self.window_s
        with self._lock:
            if now - self._swept > self.window_s:
                self._sweep(oldest)
                self._swept = now
            times = self._sent.get(self._key(frame))
            while times and times[0] < oldest:
                times.popleft()
            if times:
                times.popleft()
                return True
        return False

    def _sweep(self, oldest: float) -> None:
        for key in [k for k, times in self._sent.items() if not times or times[-1] < oldest]:
            del self._sent[key]
