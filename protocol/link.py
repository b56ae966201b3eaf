"""The operator link over Zenoh (DESIGN.md §4): key expressions, payload formats, sequence check.

Key expressions live under ``hil/<rig>/``: ``can/down`` (console -> rig CAN frames), ``can/up``
(rig -> console), ``ref`` (operator tip reference), ``telemetry/**``, ``fault/<kind>`` (commands)
with ``fault/ack`` (their acknowledgements), and liveliness tokens ``alive/<process>``.

A CAN sample is one msgpack map ``{seq, t_src, frames}``: ``seq`` numbers the sender's samples
from 0, ``t_src`` is ``time.time()`` at the source [s], ``frames`` a list of
``[arbitration_id, data, timestamp, flags, dlc]`` (timestamp [s] as the source saw the frame,
flags: FLAG_EXTENDED | FLAG_REMOTE | FLAG_ERROR). Fault commands and acks are msgpack maps too;
the fault kinds are protocol.faults', the sessions protocol.sessions'.
"""

from __future__ import annotations

import json
import time
import uuid
from dataclasses import asdict, dataclass, field
from typing import Any, Generic, TypeVar

import can
import msgpack

PREFIX = "hil"
FLAG_EXTENDED, FLAG_REMOTE, FLAG_ERROR = 1, 2, 4

REORDER_WINDOW = 8
"""Samples a receiver holds while waiting for a missing one."""
REORDER_HOLD_S = 0.02
"""Longest a receiver holds a sample while waiting for a missing one [s]."""
RESTART_FACTOR = 4
"""A sample this many windows behind the expected one means the sender restarted."""

T = TypeVar("T")


# -- key expressions ----------------------------------------------------------------------------

RESET = "reset"
"""The emulator's power-on reset: its key's last chunk, and the kind of its command and ack."""


@dataclass(frozen=True)
class LinkKeys:
    """The key expressions of one rig, ``hil/<rig>/...``."""

    rig: str

    def __post_init__(self) -> None:
        if not self.rig or any(c in self.rig for c in "/*$#?"):
            raise ValueError(f"rig name {self.rig!r}: must be non-empty without / * $ # ?")

    @classmethod
    def from_channel(cls, channel: str) -> LinkKeys:
        """Keys of the python-can channel ``hil/<rig>`` (a bare ``<rig>`` is accepted too)."""
        head, sep, rig = channel.strip().lstrip("/").partition("/")
        if not sep:
            return cls(head)
        if head != PREFIX or "/" in rig:
            raise ValueError(f"channel {channel!r}: must be {PREFIX}/<rig>")
        return cls(rig)

    @property
    def channel(self) -> str:
        return f"{PREFIX}/{self.rig}"

    @property
    def can_down(self) -> str:
        return f"{self.channel}/can/down"

    @property
    def can_up(self) -> str:
        return f"{self.channel}/can/up"

    @property
    def ref(self) -> str:
        return f"{self.channel}/ref"

    @property
    def reset(self) -> str:
        """The console's request to put the emulated rig back as at power-on (a FaultCommand
        of kind RESET, acked on ``fault/ack``)."""
        return f"{self.channel}/{RESET}"

    def telemetry(self, name: str = "**") -> str:
        return f"{self.channel}/telemetry/{name}"

    def fault(self, kind: str = "**") -> str:
        return f"{self.channel}/fault/{kind}"

    @property
    def fault_ack(self) -> str:
        return self.fault("ack")

    def alive(self, process: str = "*") -> str:
        return f"{self.channel}/alive/{process}"

    def kind_of(self, key: str) -> str | None:
        """The fault kind of a ``fault/<kind>`` key (None for other keys and for the ack)."""
        prefix = self.fault("")
        if not key.startswith(prefix):
            return None
        kind = key[len(prefix):]
        return None if kind == "ack" else kind


# -- CAN samples --------------------------------------------------------------------------------

@dataclass
class Batch:
    """One Zenoh sample of CAN frames: sender sequence number, source wall time [s], frames."""

    seq: int
    t_src: float
    frames: list[can.Message]


def _frame_row(msg: can.Message, t_src: float) -> list[Any]:
    flags = ((FLAG_EXTENDED if msg.is_extended_id else 0) | (FLAG_REMOTE if msg.is_remote_frame
             else 0) | (FLAG_ERROR if msg.is_error_frame else 0))
    return [msg.arbitration_id, bytes(msg.data), msg.timestamp or t_src, flags, msg.dlc]


def _frame_of(row: list[Any]) -> can.Message:
    arbitration_id, data, timestamp, flags, dlc = row[:5]
    return can.Message(timestamp=timestamp, arbitration_id=arbitration_id, data=data, dlc=dlc,
                       is_extended_id=bool(flags & FLAG_EXTENDED),
                       is_remote_frame=bool(flags & FLAG_REMOTE),
                       is_error_frame=bool(flags & FLAG_ERROR), check=False)


def encode_batch(seq: int, frames: list[can.Message], t_src: float | None = None) -> bytes:
    """The msgpack payload of one CAN sample; ``t_src`` defaults to ``time.time()`` now and
    stands in for frames without a timestamp."""
    t_src = time.time() if t_src is None else t_src
    return msgpack.packb({"seq": seq, "t_src": t_src,
                          "frames": [_frame_row(m, t_src) for m in frames]}, use_bin_type=True)


def decode_batch(payload: bytes) -> Batch:
    """The Batch in ``payload``; frames keep their source timestamps. Raises ValueError."""
    try:
        body = msgpack.unpackb(payload, raw=False)
        return Batch(int(body["seq"]), float(body["t_src"]),
                     [_frame_of(row) for row in body["frames"]])
    except (ValueError, KeyError, TypeError, msgpack.UnpackException) as err:
        raise ValueError(f"bad link sample: {err}") from None


@dataclass
class SequenceStats:
    """Receiver-side counts of one sample stream."""

    received: int = 0
    in_order: int = 0
    reordered: int = 0
    gaps: int = 0
    late: int = 0
    duplicates: int = 0
    restarts: int = 0

    def as_dict(self) -> dict[str, int]:
        return asdict(self)


class SequenceTracker(Generic[T]):
    """Puts samples back in ``seq`` order with a small reorder buffer, counting what went wrong.

    A sample ahead of the next expected ``seq`` is held until the missing ones arrive, until
    ``window`` samples are held or until the oldest held one waited ``hold_s`` [s]; then the
    missing samples count as a gap and are skipped (one arriving later counts as ``late`` and
    is dropped). ``reordered`` counts samples that arrived after a later one and were put back
    in place. A ``seq`` more than RESTART_FACTOR·``window`` behind means the sender restarted.
    """

    def __init__(self, window: int = REORDER_WINDOW, hold_s: float = REORDER_HOLD_S) -> None:
        self.window, self.hold_s = window, hold_s
        self.stats = SequenceStats()
        self._expected: int | None = None
        self._held: dict[int, tuple[float, T]] = {}

    @property
    def holding(self) -> int:
        """Samples held, waiting for a missing one."""
        return len(self._held)

    def push(self, seq: int, item: T, now: float) -> list[T]:
        """Accept sample ``seq`` arriving at ``now`` [s]; returns the items released, in order."""
        self.stats.received += 1
        out: list[T] = []
        if self._expected is None:
            self._expected = seq
        elif seq < self._expected:
            if self._expected - seq <= RESTART_FACTOR * self.window:
                self.stats.late += 1
                return []
            self.stats.restarts += 1
            out = self._skip_to(min(self._held)) if self._held else []
            self._held.clear()
            self._expected = seq
        if seq in self._held:
            self.stats.duplicates += 1
            return out
        if seq > self._expected:
            self._held[seq] = (now, item)
            if len(self._held) > self.window:
                out += self._skip_to(min(self._held))
            return out
        if self._held:
            self.stats.reordered += 1
        else:
            self.stats.in_order += 1
        self._expected = seq + 1
        out.append(item)
        return out + self._drain()

    def expire(self, now: float) -> list[T]:
        """Give up on missing samples once the oldest held one has waited ``hold_s`` [s]."""
        if self._held and min(t for t, _ in self._held.values()) + self.hold_s <= now:
            return self._skip_to(min(self._held))
        return []

    def _skip_to(self, seq: int) -> list[T]:
        assert self._expected is not None
        self.stats.gaps += seq - self._expected
        self._expected = seq
        return self._drain()

    def _drain(self) -> list[T]:
        out = []
        while self._expected in self._held:
            out.append(self._held.pop(self._expected)[1])
            self.stats.in_order += 1
            self._expected += 1
        return out


# -- fault commands -----------------------------------------------------------------------------

@dataclass(frozen=True)
class FaultCommand:
    """A fault request on ``fault/<kind>``: value in the kind's unit (``corrupt``: frame count)."""

    kind: str
    value: float
    frame_id: int | None = None
    request_id: str = field(default_factory=lambda: uuid.uuid4().hex[:12])

    def encode(self) -> bytes:
        return msgpack.packb({"id": self.request_id, "value": self.value,
                              "frame_id": self.frame_id}, use_bin_type=True)

    @classmethod
    def decode(cls, kind: str, payload: bytes) -> FaultCommand:
        """The command of kind ``kind`` in ``payload``; raises ValueError when malformed."""
        try:
            body = msgpack.unpackb(payload, raw=False)
            frame_id = body.get("frame_id")
            return cls(kind, float(body["value"]), None if frame_id is None else int(frame_id),
                       str(body["id"]))
        except (ValueError, KeyError, TypeError, AttributeError, msgpack.UnpackException) as err:
            raise ValueError(f"bad fault command on fault/{kind}: {err}") from None


@dataclass(frozen=True)
class FaultAck:
    """The answer to a FaultCommand: who applied it, at which wall time [s] (and rig time [s])."""

    request_id: str
    kind: str
    value: float
    frame_id: int | None
    by: str
    t_effective: float
    rig_t_s: float | None = None
    error: str | None = None

    def encode(self) -> bytes:
        return msgpack.packb(asdict(self), use_bin_type=True)

    @classmethod
    def decode(cls, payload: bytes) -> FaultAck:
        try:
            return cls(**msgpack.unpackb(payload, raw=False))
        except (ValueError, TypeError, msgpack.UnpackException) as err:
            raise ValueError(f"bad fault ack: {err}") from None

    def as_json(self) -> str:
        return json.dumps(asdict(self))
