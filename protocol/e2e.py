"""AUTOSAR E2E profile 1 protection: CRC-8 SAE J1850 in byte 0, alive counter in bits 8-11.

The data ID of every frame is its CAN id (DATAID_BOTH mode). The counter runs 0..14 and wraps
(profile 1 reserves 15).
"""

from __future__ import annotations

from dataclasses import dataclass

from e2e.crc import calculate_crc8
from e2e.p01 import e2e_p01_check, e2e_p01_protect

COUNTER_MODULO = 15


def crc8_sae_j1850(data: bytes) -> int:
    """CRC-8 SAE J1850 (poly 0x1D, init 0xFF, xor-out 0xFF); check value of b'123456789' is 0x4B."""
    return calculate_crc8(bytes(data))


def protect(data: bytearray, data_id: int, counter: int) -> None:
    """Write ``counter`` into bits 8-11 and the profile 1 CRC into byte 0, in place."""
    data[1] = (data[1] & 0xF0) | (counter % COUNTER_MODULO)
    e2e_p01_protect(data, data_id, increment_counter=False)


def crc_ok(data: bytes, data_id: int) -> bool:
    """True when byte 0 holds the profile 1 CRC of the frame."""
    return e2e_p01_check(bytearray(data), data_id)


def counter_of(data: bytes) -> int:
    """The alive counter of a protected frame."""
    return data[1] & 0x0F


@dataclass
class CounterTracker:
    """Receiver-side alive-counter check of one frame id (profile 1 semantics).

    ``max_delta`` is the largest accepted counter step: a step of 1 is in sequence, 2..max_delta
    means frames were lost in between (accepted, gap counted), 0 is a repeated frame, larger is a
    jump (dropped; the tracker resynchronises on the frame).
    """

    max_delta: int = 3
    last: int | None = None

    def step(self, counter: int) -> tuple[str, int]:
        """Classify ``counter``: returns (verdict, lost) with verdict in ok/repeated/lost/jump."""
        if self.last is None:
            self.last = counter
            return "ok", 0
        delta = (counter - self.last) % COUNTER_MODULO
        if delta == 0:
            return "repeated", 0
        self.last = counter
        if delta == 1:
            return "ok", 0
        if delta <= self.max_delta:
            return "lost", delta - 1
        return "jump", 0
