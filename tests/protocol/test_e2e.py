"""Known-answer tests of CRC-8 SAE J1850 and of AUTOSAR E2E profile 1 framing."""

import pytest

from protocol import e2e
from protocol.frames import FrameChecker, FrameEncoder, message


def crc8_bitwise(data: bytes, init: int, xor_out: int) -> int:
    """Reference CRC-8, polynomial 0x1D, computed bit by bit (independent of the e2e package)."""
    crc = init
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ xor_out


def test_crc8_sae_j1850_check_value():
    assert e2e.crc8_sae_j1850(b"123456789") == 0x4B
    assert crc8_bitwise(b"123456789", 0xFF, 0xFF) == 0x4B


def test_profile1_crc_covers_data_id_and_payload():
    """Profile 1 (DATAID_BOTH): J1850 polynomial, start 0x00, over [id low, id high, bytes 1..7]."""
    data = bytearray([0x00, 0x05, 0x11, 0x22, 0x33, 0x44, 0x55, 0x66])
    e2e.protect(data, 0x181, counter=5)
    assert data[0] == 0xEF
    assert data[0] == crc8_bitwise(bytes([0x81, 0x01]) + bytes(data[1:]), 0x00, 0x00)
    assert e2e.crc_ok(bytes(data), 0x181)
    assert not e2e.crc_ok(bytes(data), 0x182), "the data id must be part of the CRC"


def test_counter_runs_0_to_14_and_wraps():
    enc = FrameEncoder()
    counters = [e2e.counter_of(enc.encode("SYNC", Tick=i).data) for i in range(32)]
    assert counters[:16] == list(range(15)) + [0]
    assert max(counters) == 14


@pytest.mark.parametrize("steps, verdicts, lost", [
    ([1, 2, 3], ["ok", "ok", "ok"], 0),
    ([1, 1], ["ok", "repeated"], 0),
    ([1, 3], ["ok", "lost"], 1),
    ([13, 14, 0, 1], ["ok", "ok", "ok", "ok"], 0),
    ([1, 9, 10], ["ok", "jump", "ok"], 0),
])
def test_counter_tracker(steps, verdicts, lost):
    tracker = e2e.CounterTracker(max_delta=3)
    got = [tracker.step(c) for c in steps]
    assert [v for v, _ in got] == verdicts
    assert sum(n for _, n in got) == lost


def test_checker_classifies_each_fault():
    import can

    enc, checker = FrameEncoder(), FrameChecker()
    good = enc.encode("DRIVE_CMD", ThetaMRef=0.25, Enable=1)
    assert checker.check(good).verdict == "ok"
    assert checker.check(good).verdict == "repeated"
    corrupted = bytearray(enc.encode("DRIVE_CMD", ThetaMRef=0.25).data)
    corrupted[3] ^= 0x10
    assert checker.check(can.Message(arbitration_id=0x101, data=corrupted,
                                     is_extended_id=False)).verdict == "bad_crc"
    short = can.Message(arbitration_id=0x101, data=bytes(good.data[:6]), is_extended_id=False)
    assert checker.check(short).verdict == "wrong_length"
    unknown = can.Message(arbitration_id=0x3FF, data=bytes(8), is_extended_id=False)
    assert checker.check(unknown).verdict == "unknown_id"
    raw = bytearray(message("DRIVE_CMD").encode(
        {"Crc": 0, "Counter": 0, "Enable": 1, "FaultReset": 0, "ThetaMRef": 9.0, "SyncTick": 0},
        strict=False))
    e2e.protect(raw, 0x101, counter=2)
    out_of_range = can.Message(arbitration_id=0x101, data=raw, is_extended_id=False)
    assert checker.check(out_of_range).verdict == "out_of_range"
    assert checker.dropped == 5
    assert checker.counts["ok"] == 1


def test_strict_encoding_rejects_out_of_range():
    with pytest.raises(ValueError, match="ThetaMRef"):
        FrameEncoder().encode("DRIVE_CMD", ThetaMRef=7.0)
