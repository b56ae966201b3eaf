"""Finding each replayed step's DRIVE_CMD in a HIL run's bus log (rig.runs.replay): the gateway
restamps a command's SyncTick with the tick it is due at, so a step's command is the next one in
the log's order carrying the recorded (sent, limited) value at the round trip (due tick − step
tick) of the step before; where that fails (a delay jump, a late command) it is searched ahead
and the new round trip confirmed on the next steps. Set points [rad], ticks as full counts.
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np

from controller.commander import THETA_REF
from protocol.frames import TICK_STAMP_MODULO

HALF_LSB_RAD = abs(THETA_REF.scale) / 2  # two set points within this are the same DBC value
SEARCH_FRAMES = 4096  # how far ahead in the log a command is looked for at a new round trip
CONFIRM_STEPS = 4  # a new round trip must carry at least all but one of the next steps' commands
MAX_ROUND_TRIP_TICKS = TICK_STAMP_MODULO // 4


class CommandMatcher:
    """Finds the DRIVE_CMD of each step in the log's commands (``due`` tick, ``value`` [rad]),
    in order (module docstring)."""

    def __init__(self, due: np.ndarray, value: np.ndarray) -> None:
        self.due, self.value = due, value
        self._by_due: dict[int, list[int]] = defaultdict(list)
        for j, d in enumerate(due.tolist()):
            self._by_due[d].append(j)

    def match(self, ticks: np.ndarray, sent: np.ndarray, after: int = -1
              ) -> tuple[np.ndarray, np.ndarray]:
        """For each step (full tick, value sent [rad]): the index of its command in the log (-1:
        not on the bus) and the round trip [ticks] it was found at; ``after``: the last index
        taken by an earlier segment."""
        n = len(ticks)
        index, trip = np.full(n, -1, dtype=np.int64), np.zeros(n, dtype=np.int64)
        offset: int | None = None
        for i in range(n):
            if sent[i] != sent[i]:
                continue  # nothing sent
            j = -1 if offset is None else self._at(int(ticks[i]) + offset, sent[i], after)
            if j < 0:
                j, found = self._search(ticks, sent, i, after)
                offset = found if j >= 0 else offset
            if j >= 0:
                index[i], trip[i], after = j, offset, j
        self._claim_late(ticks, sent, index, trip)
        return index, trip

    def _claim_late(self, ticks: np.ndarray, sent: np.ndarray, index: np.ndarray,
                    trip: np.ndarray) -> None:
        """Steps left without a command between two that have one, whose commands are in the
        log between theirs with another due tick (late at the gateway, which restamps a late
        command with a later tick): taken in order by value, so that they are compared as
        steps, not as held outputs (holds_before)."""
        matched = np.nonzero(index >= 0)[0]
        for a, b in zip(matched[:-1].tolist(), matched[1:].tolist(), strict=True):
            j, end = int(index[a]) + 1, int(index[b])
            for i in range(a + 1, b):
                if j >= end:
                    break
                if sent[i] != sent[i]:
                    continue
                k = j
                while k < end and abs(self.value[k] - sent[i]) > HALF_LSB_RAD:
                    k += 1
                if k < end:
                    index[i], trip[i], j = k, int(self.due[k] - ticks[i]), k + 1

    def _at(self, due: int, value: float, after: int) -> int:
        for j in self._by_due.get(due, ()):
            if j > after and abs(self.value[j] - value) <= HALF_LSB_RAD:
                return j
        return -1

    def _search(self, ticks: np.ndarray, sent: np.ndarray, i: int, after: int) -> tuple[int, int]:
        """The first command ahead with step i's value at a round trip the next steps confirm."""
        lo = after + 1
        window = self.value[lo:lo + SEARCH_FRAMES]
        for j in (np.nonzero(np.abs(window - sent[i]) <= HALF_LSB_RAD)[0] + lo).tolist():
            offset = int(self.due[j] - ticks[i])
            if 0 <= offset <= MAX_ROUND_TRIP_TICKS and self._confirmed(ticks, sent, i, j, offset):
                return j, offset
        return -1, 0

    def _confirmed(self, ticks: np.ndarray, sent: np.ndarray, i: int, j: int, offset: int
                   ) -> bool:
        nxt = range(i + 1, min(i + 1 + CONFIRM_STEPS, len(ticks)))
        found = 0
        for m in nxt:
            k = self._at(int(ticks[m]) + offset, sent[m], j)
            if k >= 0:
                found, j = found + 1, k
        return found >= len(nxt) - (1 if len(nxt) == CONFIRM_STEPS else 0)


def holds_before(index: np.ndarray) -> dict[int, list[int]]:
    """The log's commands between two steps' commands (held outputs, sent while the sensors were
    stale) by the step they came before: {step: [command index, ...]}."""
    out: dict[int, list[int]] = {}
    matched = np.nonzero(index >= 0)[0]
    for a, b in zip(matched[:-1], matched[1:], strict=True):
        if index[b] > index[a] + 1:
            out[int(b)] = list(range(int(index[a]) + 1, int(index[b])))
    return out
