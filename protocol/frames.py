"""Frame codecs of the rig, through cantools with strict encoding, and the receiver-side checker.

Every data frame is E2E protected (protocol.e2e). The checker classifies each received frame as
ok, lost (accepted, frames missing before it), bad_crc, repeated, jump, wrong_length, unknown_id or
out_of_range, and counts each class. Signal values are in the DBC's units (rad, N·m, V).
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field
from functools import cache, lru_cache
from pathlib import Path

import can
import cantools
from cantools.database.can import Database, Message, Signal

from protocol import e2e

DBC_PATH = Path(__file__).with_name("flexhil.dbc")
E2E_SIGNALS = ("Crc", "Counter")
ACCEPTED = ("ok", "lost")
VERDICTS = (
    "ok", "lost", "bad_crc", "repeated", "jump", "wrong_length", "unknown_id", "out_of_range",
)


@lru_cache(maxsize=1)
def database() -> Database:
    """The rig's DBC, loaded once (strict: overlapping signals are an error)."""
    return cantools.database.load_file(DBC_PATH, strict=True)


def message(name: str) -> Message:
    """The DBC message called ``name``."""
    return database().get_message_by_name(name)


class Layout:
    """The bit layout of one DBC message, compiled for fast packing (``Layout.of(frame_id)``).

    Same arithmetic as cantools (raw = round((value - offset) / scale), value = raw · scale +
    offset) on one little-endian integer, about 10x faster per frame; cantools stays the
    reference (tests/protocol compare the two on every message) and reports errors.
    """

    __slots__ = ("message", "fields", "zeros", "bounds")

    def __init__(self, msg: Message) -> None:
        self.message = msg
        self.fields = []
        for sig in msg.signals:
            if sig.byte_order != "little_endian" or sig.is_float or sig.is_multiplexer:
                raise ValueError(f"{msg.name}.{sig.name}: only little-endian integer signals")
            self.fields.append((sig.name, sig.start, (1 << sig.length) - 1, sig.length,
                                sig.is_signed, sig.scale, sig.offset, sig.minimum, sig.maximum))
        self.zeros = {sig.name: 0 for sig in msg.signals}
        self.bounds = tuple(_bounds(sig) for sig in msg.signals)

    @staticmethod
    @cache
    def of(frame_id: int) -> Layout:
        return Layout(database().get_message_by_frame_id(frame_id))

    @staticmethod
    @cache
    def named(name: str) -> Layout:
        return Layout.of(message(name).frame_id)

    def in_range(self, signals: dict[str, float]) -> bool:
        """Every decoded value within its DBC range, give or take half a step of its scale."""
        return all(lo <= signals[name] <= hi for name, lo, hi in self.bounds)

    def encode(self, values: dict[str, float]) -> bytearray:
        """Pack ``values`` (every signal, DBC units); ValueError names a value out of range."""
        bits = 0
        for name, start, mask, length, signed, scale, offset, lo, hi in self.fields:
            value = values[name]
            if (lo is not None and value < lo) or (hi is not None and value > hi):
                return self._cantools_encode(values)  # it raises with cantools' message
            raw = round((value - offset) / scale)
            if signed:
                if not -(1 << (length - 1)) <= raw < (1 << (length - 1)):
                    return self._cantools_encode(values)
            elif not 0 <= raw <= mask:
                return self._cantools_encode(values)
            bits |= (raw & mask) << start
        return bytearray(bits.to_bytes(self.message.length, "little"))

    def decode(self, data: bytes) -> dict[str, float]:
        """Signal values (DBC units, no choice names) of a frame of this message's length."""
        bits = int.from_bytes(data, "little")
        out = {}
        for name, start, mask, length, signed, scale, offset, _, _ in self.fields:
            raw = (bits >> start) & mask
            if signed and raw >> (length - 1):
                raw -= 1 << length
            out[name] = raw * scale + offset
        return out

    def _cantools_encode(self, values: dict[str, float]) -> bytearray:
        try:
            return bytearray(self.message.encode(values, strict=True, scaling=True))
        except cantools.database.EncodeError as err:
            raise ValueError(f"{self.message.name}: {err}") from None


class FrameEncoder:
    """Encodes the frames one node sends, keeping one alive counter per frame."""

    def __init__(self) -> None:
        self._counters: dict[int, int] = {}

    def encode(self, name: str, **signals: float) -> can.Message:
        """A protected ``can.Message`` of frame ``name``; out-of-range values raise ValueError."""
        layout = Layout.named(name)
        frame_id = layout.message.frame_id
        counter = (self._counters.get(frame_id, -1) + 1) % e2e.COUNTER_MODULO
        self._counters[frame_id] = counter
        data = layout.encode({**layout.zeros, **signals})
        e2e.protect(data, frame_id, counter)
        return can.Message(arbitration_id=frame_id, data=data, is_extended_id=False)


@dataclass(frozen=True)
class Checked:
    """Result of checking one frame: verdict, frame name and decoded signals (when accepted)."""

    verdict: str
    name: str | None = None
    signals: dict[str, float] = field(default_factory=dict)
    lost: int = 0

    @property
    def accepted(self) -> bool:
        return self.verdict in ACCEPTED


class FrameChecker:
    """Receiver-side integrity check with counts per verdict and lost-frame total."""

    def __init__(self, max_delta: int = 3) -> None:
        self.counts: Counter[str] = Counter()
        self.lost_frames = 0
        self._max_delta = max_delta
        self._trackers: dict[int, e2e.CounterTracker] = {}

    def check(self, frame: can.Message) -> Checked:
        """Classify ``frame`` and, when it is accepted, decode it."""
        result = self._classify(frame)
        self.counts[result.verdict] += 1
        self.lost_frames += result.lost
        return result

    @property
    def dropped(self) -> int:
        """Frames rejected for any reason."""
        return sum(n for verdict, n in self.counts.items() if verdict not in ACCEPTED)

    def _classify(self, frame: can.Message) -> Checked:
        try:
            layout = Layout.of(frame.arbitration_id)
        except KeyError:
            return Checked("unknown_id")
        msg = layout.message
        if frame.is_extended_id or frame.dlc != msg.length:
            return Checked("wrong_length", msg.name)
        data = bytes(frame.data)
        if not e2e.crc_ok(data, msg.frame_id):
            return Checked("bad_crc", msg.name)
        signals = layout.decode(data)
        if not layout.in_range(signals):
            return Checked("out_of_range", msg.name)
        tracker = self._trackers.setdefault(msg.frame_id, e2e.CounterTracker(self._max_delta))
        verdict, lost = tracker.step(int(signals["Counter"]))
        return Checked(verdict, msg.name, signals, lost)

    def reset_sequence(self, frame_id: int | None = None) -> None:
        """Forget the counter history (of one id, or all), e.g. after a sender restarts."""
        if frame_id is None:
            self._trackers.clear()
        else:
            self._trackers.pop(frame_id, None)


def _bounds(sig: Signal) -> tuple[str, float, float]:
    """(name, lowest, highest) value a decoded ``sig`` may take: its DBC range widened by half a
    step of its scale (no bound: infinite)."""
    half = abs(sig.scale) / 2
    lo = -math.inf if sig.minimum is None else sig.minimum - half
    hi = math.inf if sig.maximum is None else sig.maximum + half
    return sig.name, lo, hi


def cycle_time_s(name: str) -> float:
    """The DBC cycle time (GenMsgCycleTime) of frame ``name`` in seconds."""
    return message(name).cycle_time / 1000.0


def bits_on_wire(dlc: int) -> int:
    """Worst-case bits of a classic standard-id data frame with ``dlc`` bytes, stuffing included."""
    payload = 34 + 8 * dlc
    return payload + (payload - 1) // 4 + 13


def choice_values(frame: str, signal: str) -> dict[str, int]:
    """The DBC value table of ``frame.signal`` as name -> raw value."""
    choices = message(frame).get_signal_by_name(signal).choices or {}
    return {str(name): int(raw) for raw, name in choices.items()}


def choice_names(frame: str, signal: str) -> dict[int, str]:
    """The DBC value table of ``frame.signal`` as raw value -> name."""
    return {raw: name for name, raw in choice_values(frame, signal).items()}


TICK_STAMPS = {"SYNC": "Tick", "DRIVE_CMD": "SyncTick"}
TICK_STAMP_MODULO = 1 << 16  # ENCODER, GAUGE and DRIVE_CMD carry the low 16 bits of the SYNC tick


def stamp_offset(stamp: int, tick: int) -> int:
    """Ticks from ``tick`` to the nearest tick whose low 16 bits are ``stamp`` (negative: before
    it), in [-32768, 32768); either may be a full tick count or its low 16 bits."""
    half = TICK_STAMP_MODULO // 2
    return (stamp - tick + half) % TICK_STAMP_MODULO - half


@lru_cache(maxsize=1)
def _stamp_ids() -> dict[int, tuple[Message, str]]:
    return {message(name).frame_id: (message(name), sig) for name, sig in TICK_STAMPS.items()}


def tick_stamp(frame: can.Message) -> int | None:
    """The SYNC tick (low 16 bits) a SYNC or DRIVE_CMD frame carries; None for any other frame
    and for one that does not decode (no integrity check: a forwarder must not judge)."""
    entry = _stamp_ids().get(frame.arbitration_id)
    if entry is None or frame.dlc != entry[0].length:
        return None
    msg, sig = entry
    return int(Layout.of(msg.frame_id).decode(bytes(frame.data))[sig]) % TICK_STAMP_MODULO


def restamp(frame: can.Message, stamp: int) -> int | None:
    """Set the tick (low 16 bits) a DRIVE_CMD carries to ``stamp`` and protect it again, alive
    counter kept; returns the tick it carried before. None, the frame untouched, for any other
    frame and for one of the wrong length, with a bad CRC or a value out of its DBC range (a
    forwarder never turns a bad frame into a good one)."""
    entry = _stamp_ids().get(frame.arbitration_id)
    if entry is None or entry[0].name != "DRIVE_CMD" or frame.dlc != entry[0].length:
        return None
    msg, sig = entry
    data = bytes(frame.data)
    if not e2e.crc_ok(data, msg.frame_id):
        return None
    layout = Layout.of(msg.frame_id)
    values = layout.decode(data)
    if not layout.in_range(values):
        return None
    before = int(values[sig]) % TICK_STAMP_MODULO
    values[sig] = stamp % TICK_STAMP_MODULO
    try:
        packed = layout.encode(values)
    except ValueError:  # a value on its range's edge that does not encode back: leave it
        return None
    e2e.protect(packed, msg.frame_id, e2e.counter_of(data))
    frame.data = packed
    return before


DRIVE_STATES = choice_values("DRIVE_STATUS", "State")
"""DRIVE_STATUS State name -> value (DISABLED, ENABLED, FAULT)."""
NODE_STATES = choice_values("HEARTBEAT_EMULATOR", "NodeState")
"""HEARTBEAT NodeState name -> value (BOOT, RUNNING, STOPPING, FAULT; the same in every
HEARTBEAT frame of the DBC)."""
