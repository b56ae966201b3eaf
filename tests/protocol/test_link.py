"""Link payload format, key expressions and the receiver's sequence tracker."""

import can
import pytest

from protocol.link import (
    FaultAck,
    FaultCommand,
    LinkKeys,
    SequenceTracker,
    decode_batch,
    encode_batch,
)


def test_keys_live_under_hil_rig():
    keys = LinkKeys.from_channel("hil/bench1")
    assert keys == LinkKeys.from_channel("bench1")
    assert keys.can_down == "hil/bench1/can/down"
    assert keys.can_up == "hil/bench1/can/up"
    assert keys.ref == "hil/bench1/ref"
    assert keys.telemetry() == "hil/bench1/telemetry/**"
    assert keys.fault("delay") == "hil/bench1/fault/delay"
    assert keys.fault_ack == "hil/bench1/fault/ack"
    assert keys.alive("gateway") == "hil/bench1/alive/gateway"
    assert keys.kind_of("hil/bench1/fault/link-cut") == "link-cut"
    assert keys.kind_of("hil/bench1/fault/ack") is None
    for bad in ("other/bench1", "hil/a/b", "hil/", "hil/x*"):
        with pytest.raises(ValueError):
            LinkKeys.from_channel(bad)


def test_batch_round_trip_keeps_frames_flags_and_times():
    frames = [can.Message(arbitration_id=0x101, data=bytes(range(8)), is_extended_id=False,
                          timestamp=12.5),
              can.Message(arbitration_id=0x1ABCDEF, data=b"\x01", is_extended_id=True),
              can.Message(arbitration_id=0x7FF, is_remote_frame=True, dlc=3,
                          is_extended_id=False)]
    batch = decode_batch(encode_batch(41, frames, t_src=100.25))
    assert (batch.seq, batch.t_src, len(batch.frames)) == (41, 100.25, 3)
    for sent, got in zip(frames, batch.frames, strict=True):
        assert got.equals(sent, timestamp_delta=None)
    assert batch.frames[0].timestamp == 12.5
    assert batch.frames[1].timestamp == 100.25, "frames without a time take t_src"
    with pytest.raises(ValueError, match="bad link sample"):
        decode_batch(b"\x93\x01")


def test_tracker_in_order_passes_straight_through():
    tr = SequenceTracker(window=4)
    assert [x for s in range(10) for x in tr.push(s, s, 0.0)] == list(range(10))
    assert tr.stats.in_order == 10 and tr.stats.gaps == tr.stats.reordered == 0


def test_tracker_puts_swapped_samples_back_in_order():
    tr = SequenceTracker(window=4)
    out = []
    for seq in (0, 2, 1, 3, 5, 4):
        out += tr.push(seq, seq, 0.0)
    assert out == [0, 1, 2, 3, 4, 5]
    assert tr.stats.reordered == 2 and tr.stats.gaps == 0


def test_tracker_skips_a_lost_sample_when_the_window_fills_and_counts_the_gap():
    tr = SequenceTracker(window=3)
    out = []
    for seq in (0, 1, 3, 4, 5, 6, 7):
        out += tr.push(seq, seq, 0.0)
    assert out == [0, 1, 3, 4, 5, 6, 7]
    assert tr.stats.gaps == 1
    assert tr.push(2, 2, 0.0) == [] and tr.stats.late == 1


def test_tracker_releases_held_samples_after_the_hold_time():
    tr = SequenceTracker(window=8, hold_s=0.02)
    assert tr.push(0, 0, 0.0) == [0]
    assert tr.push(2, 2, 0.001) == []
    assert tr.expire(0.01) == []
    assert tr.expire(0.03) == [2]
    assert tr.stats.gaps == 1 and tr.holding == 0


def test_tracker_counts_duplicates_and_follows_a_restarted_sender():
    tr = SequenceTracker(window=4)
    for seq in range(100):
        tr.push(seq, seq, 0.0)
    assert tr.push(99, 99, 0.0) == [] and tr.stats.late == 1
    assert tr.push(0, "new", 0.0) == ["new"] and tr.stats.restarts == 1
    assert tr.push(1, "next", 0.0) == ["next"]


def test_fault_command_and_ack_round_trip():
    cmd = FaultCommand("corrupt", 5.0, 0x181)
    assert FaultCommand.decode("corrupt", cmd.encode()) == cmd
    ack = FaultAck(cmd.request_id, "corrupt", 5.0, 0x181, "emulator", 1.5e9, rig_t_s=3.25)
    assert FaultAck.decode(ack.encode()) == ack
    with pytest.raises(ValueError):
        FaultCommand.decode("delay", b"\x01")
