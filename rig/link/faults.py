"""The link faults the gateway applies (protocol.faults kinds with owner ``gateway``, and
``corrupt`` of the frames it carries), each a function on the link's two delay lines.

Values are checked against their ranges in protocol.faults; a request that cannot be applied is
answered with the reason instead. A delay change applies to frames arriving after it
(rig.link.delayline); a cut drops what arrives in both directions while it lasts.
"""

from __future__ import annotations

import queue
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import can

from protocol.faults import GATEWAY, KINDS, owner
from protocol.link import FaultAck, FaultCommand, LinkKeys
from protocol.timing import TS_S
from rig.link.delayline import DelayLine


@dataclass
class LinkFaults:
    """What link faults change: the forward (can/down -> rig bus) and return lines (of CAN
    frames in the gateway, of plain numbers in SIL), and the frames still to corrupt per frame
    id; ``log`` tells each change."""

    forward: DelayLine[Any]
    back: DelayLine[Any]
    log: Callable[[str], None]
    corrupt: Counter[int] = field(default_factory=Counter)

    def apply(self, cmd: FaultCommand, now: float) -> str | None:
        """Apply ``cmd`` at ``now`` [s]; None, or why it was rejected (also logged)."""
        why = self._problem(cmd)
        if why is None:
            APPLIERS[cmd.kind](self, cmd, now)
            return None
        self.log(f"fault {cmd.kind} {cmd.value:g} rejected: {why}")
        return why

    def maybe_corrupt(self, frame: can.Message) -> bool:
        """Give ``frame`` a bad CRC if a corrupt fault asks for it; True when it did."""
        if self.corrupt and self.corrupt[frame.arbitration_id] > 0:
            self.corrupt[frame.arbitration_id] -= 1
            frame.data[0] ^= 0xFF
            return True
        return False

    @staticmethod
    def _problem(cmd: FaultCommand) -> str | None:
        kind = KINDS.get(cmd.kind)
        if kind is None or cmd.kind not in APPLIERS:
            return f"unknown fault kind {cmd.kind!r}"
        try:
            if owner(cmd.kind, cmd.frame_id) != GATEWAY:
                return f"frame id 0x{cmd.frame_id:X} is sent by the emulator, not carried"
        except ValueError as err:
            return str(err)
        except KeyError:
            return f"frame id 0x{cmd.frame_id:X} is not in the DBC"
        why = kind.problem(cmd.value)
        return None if why is None else f"{kind.field} = {cmd.value:g}: {why}"


def _delay(link: LinkFaults, cmd: FaultCommand, now: float) -> None:
    link.log(f"fault delay: forward delay {link.forward.delay:g} -> {cmd.value:g} s")
    link.forward.delay = cmd.value


def _return_delay(link: LinkFaults, cmd: FaultCommand, now: float) -> None:
    link.log(f"fault return-delay: return delay {link.back.delay:g} -> {cmd.value:g} s")
    link.back.delay = cmd.value


def _jitter(link: LinkFaults, cmd: FaultCommand, now: float) -> None:
    link.log(f"fault jitter: {link.forward.jitter:g} -> {cmd.value:g} s")
    link.forward.jitter = link.back.jitter = cmd.value


def _loss(link: LinkFaults, cmd: FaultCommand, now: float) -> None:
    link.log(f"fault loss: {link.forward.loss:g} -> {cmd.value:g}")
    link.forward.loss = link.back.loss = cmd.value


def _cut(link: LinkFaults, cmd: FaultCommand, now: float) -> None:
    link.log(f"fault link-cut: both directions cut for {cmd.value:g} s")
    link.forward.cut(now, cmd.value)
    link.back.cut(now, cmd.value)


def _corrupt(link: LinkFaults, cmd: FaultCommand, now: float) -> None:
    link.log(f"fault corrupt: next {cmd.value:g} frames 0x{cmd.frame_id:X} get a bad CRC")
    link.corrupt[cmd.frame_id] += int(cmd.value)  # type: ignore[index]


APPLIERS: dict[str, Callable[[LinkFaults, FaultCommand, float], None]] = {
    "delay": _delay, "return-delay": _return_delay, "jitter": _jitter, "loss": _loss,
    "link-cut": _cut, "corrupt": _corrupt,
}


class FaultRequests:
    """Fault requests on ``fault/<kind>`` for the gateway: taken from Zenoh (:meth:`on_sample`),
    applied by the release loop (:meth:`apply_pending`) under ``lock`` and acknowledged, with the
    wall time [s] they took effect or the reason they were rejected; ``answered`` keeps the
    acks."""

    def __init__(self, keys: LinkKeys, faults: LinkFaults, lock: threading.Lock,
                 wake: Callable[[], None], log: Callable[[str], None]) -> None:
        self.keys, self.faults, self.lock, self.wake, self.log = keys, faults, lock, wake, log
        self.answered: list[dict[str, Any]] = []
        self._pending: queue.SimpleQueue[FaultCommand] = queue.SimpleQueue()

    def on_sample(self, sample: Any) -> None:
        """A request (Zenoh's thread): queued when it is the gateway's, or unknown (then it is
        answered with the reason)."""
        kind = self.keys.kind_of(str(sample.key_expr))
        if kind is None:
            return
        try:
            cmd = FaultCommand.decode(kind, sample.payload.to_bytes())
        except ValueError as err:
            self.log(f"gateway: {err}")
            return
        try:
            ours = owner(kind, cmd.frame_id) == GATEWAY
        except (ValueError, KeyError):
            ours = True
        if ours:
            self._pending.put(cmd)
        self.wake()

    def apply_pending(self, now: float, publish: Callable[[bytes], Any],
                      tick_at: Callable[[float], int | None] = lambda _: None) -> None:
        """Apply the queued requests at ``now`` [s] and ``publish`` each ack (its ``rig_t_s``
        the rig time of ``tick_at(now)``, the rig tick then; None: not known yet)."""
        if self._pending.empty():
            return
        tick = tick_at(now)
        while not self._pending.empty():
            cmd = self._pending.get()
            with self.lock:
                error = self.faults.apply(cmd, now)
            ack = FaultAck(cmd.request_id, cmd.kind, cmd.value, cmd.frame_id, GATEWAY,
                           time.time(), rig_t_s=None if tick is None else round(tick * TS_S, 6),
                           error=error)
            self.answered.append(asdict(ack))
            publish(ack.encode())
