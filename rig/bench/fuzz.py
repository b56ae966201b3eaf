"""Fuzzed frames for the emulator's frame handling (DESIGN §3 safety envelope): random ids, DLCs
and payloads, and DRIVE_CMDs with valid E2E carrying random set points, bits and counters.

The frame builders serve the property-based tests and the flood benchmark alike; a frame's
``kind`` is what it was built to be, so its receiver's verdict can be checked against it (a
random payload passes CRC-8 once in 256: its verdict is any).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import can
import numpy as np

from protocol import e2e
from protocol.frames import TICK_STAMP_MODULO, Layout, database, message

DRIVE_CMD = message("DRIVE_CMD")
THETA_REF = DRIVE_CMD.get_signal_by_name("ThetaMRef")
DBC_IDS = tuple(m.frame_id for m in database().messages)
KINDS = ("random", "valid_cmd", "bad_crc", "wrong_length", "unknown_id")
VERDICT_OF = {"bad_crc": "bad_crc", "wrong_length": "wrong_length", "unknown_id": "unknown_id"}


def drive_cmd(theta_m_ref_rad: float, enable: bool, fault_reset: bool, sync_tick: int,
              counter: int) -> can.Message:
    """A DRIVE_CMD with valid E2E (CRC and ``counter``) whatever its set point (within the
    DBC's range, so the frame itself is valid)."""
    data = Layout.of(DRIVE_CMD.frame_id).encode(
        {"Crc": 0, "Counter": 0, "Enable": int(enable), "FaultReset": int(fault_reset),
         "ThetaMRef": theta_m_ref_rad, "SyncTick": sync_tick % TICK_STAMP_MODULO})
    e2e.protect(data, DRIVE_CMD.frame_id, counter)
    return can.Message(arbitration_id=DRIVE_CMD.frame_id, data=data, is_extended_id=False)


def raw_frame(frame_id: int, data: bytes) -> can.Message:
    return can.Message(arbitration_id=frame_id, data=data, is_extended_id=False)


def bad_crc(frame: can.Message, bit: int) -> can.Message:
    """``frame`` with one payload bit flipped (CRC-8 detects every single-bit error)."""
    data = bytearray(frame.data)
    data[1 + bit // 8 % 7] ^= 1 << (bit % 8)
    return raw_frame(frame.arbitration_id, bytes(data))


def unused_id(value: int) -> int:
    """An 11-bit id the DBC does not define, from any integer."""
    frame_id = value % 0x800
    while frame_id in DBC_IDS:
        frame_id = (frame_id + 1) % 0x800
    return frame_id


@dataclass
class Fuzzer:
    """Random frames on a seeded generator; ``valid_share`` of them DRIVE_CMDs with valid E2E
    (set point uniform over the DBC range, counter in sequence, repeated or jumping, due
    near ``tick``). ``made`` counts the frames by kind."""

    seed: int = 0
    valid_share: float = 0.05
    made: Counter[str] = field(default_factory=Counter)

    def __post_init__(self) -> None:
        self.rng = np.random.default_rng(self.seed)
        self._counter = 0

    def frame(self, tick: int) -> tuple[str, can.Message]:
        rng = self.rng
        if rng.random() < self.valid_share:
            kind, frame = "valid_cmd", self._valid(tick)
        else:
            kind = str(rng.choice(KINDS[:1] + KINDS[2:]))
            frame = self._bad(kind, tick)
        self.made[kind] += 1
        return kind, frame

    def _valid(self, tick: int) -> can.Message:
        rng = self.rng
        self._counter += int(rng.choice([0, 1, 1, 1, 2, 5]))  # repeated, in sequence, jumping
        theta = float(rng.uniform(THETA_REF.minimum, THETA_REF.maximum))
        return drive_cmd(theta, bool(rng.random() < 0.9), bool(rng.random() < 0.05),
                         tick + int(rng.integers(-20, 200)), self._counter)

    def _bad(self, kind: str, tick: int) -> can.Message:
        rng = self.rng
        if kind == "random":
            frame_id = int(rng.choice(DBC_IDS)) if rng.random() < 0.5 else int(rng.integers(0x800))
            return raw_frame(frame_id, rng.bytes(int(rng.integers(0, 9))))
        if kind == "unknown_id":
            return raw_frame(unused_id(int(rng.integers(0x800))), rng.bytes(8))
        frame = self._valid(tick)
        if kind == "bad_crc":
            return bad_crc(frame, int(rng.integers(56)))
        return raw_frame(frame.arbitration_id, bytes(frame.data[:int(rng.integers(0, 8))]))
