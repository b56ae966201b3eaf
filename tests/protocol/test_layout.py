"""protocol.frames.Layout packs and unpacks every DBC message exactly as cantools does."""

from __future__ import annotations

import numpy as np
import pytest

from protocol.frames import FrameEncoder, Layout, database


def random_values(msg, rng: np.random.Generator) -> dict[str, float]:
    values = {}
    for sig in msg.signals:
        raw_lo, raw_hi = ((sig.minimum - sig.offset) / sig.scale, (sig.maximum - sig.offset)
                          / sig.scale)
        raw = int(rng.integers(int(np.ceil(raw_lo)), int(np.floor(raw_hi)) + 1))
        values[sig.name] = raw * sig.scale + sig.offset
    return values


@pytest.mark.parametrize("msg", database().messages, ids=lambda m: m.name)
def test_layout_matches_cantools_on_every_message(msg) -> None:
    rng = np.random.default_rng(msg.frame_id)
    layout = Layout.of(msg.frame_id)
    for _ in range(300):
        values = random_values(msg, rng)
        packed = layout.encode(values)
        assert bytes(packed) == msg.encode(values, strict=True, scaling=True)
        theirs = msg.decode(bytes(packed), decode_choices=False, scaling=True)
        assert layout.decode(bytes(packed)) == theirs
        junk = rng.integers(0, 256, msg.length, dtype=np.uint8).tobytes()
        assert layout.decode(junk) == msg.decode(junk, decode_choices=False, scaling=True,
                                                 allow_truncated=False)


def test_out_of_range_values_are_refused_with_the_signal_named() -> None:
    with pytest.raises(ValueError, match="DRIVE_CMD.*ThetaMRef"):
        FrameEncoder().encode("DRIVE_CMD", ThetaMRef=7.0)
    with pytest.raises(ValueError, match="DRIVE_STATUS.*State"):
        FrameEncoder().encode("DRIVE_STATUS", State=3)


def test_a_restamped_drive_cmd_checks_keeps_its_counter_and_carries_the_new_tick() -> None:
    from protocol.frames import FrameChecker, FrameEncoder, restamp

    enc, checker = FrameEncoder(), FrameChecker()
    for i in range(20):
        frame = enc.encode("DRIVE_CMD", ThetaMRef=0.1 * i - 1, Enable=1, SyncTick=i)
        counter = frame.data[1] & 0x0F
        assert restamp(frame, 65_530 + 3 * i) == i, "returns the tick it carried"
        checked = checker.check(frame)
        assert checked.verdict == "ok", "CRC valid again, counter sequence unbroken"
        assert checked.signals["SyncTick"] == (65_530 + 3 * i) % 65_536
        assert checked.signals["ThetaMRef"] == pytest.approx(0.1 * i - 1, abs=1e-5)
        assert frame.data[1] & 0x0F == counter


def test_restamp_leaves_bad_and_other_frames_as_they_are() -> None:
    from protocol.frames import FrameEncoder, restamp

    enc = FrameEncoder()
    bad = enc.encode("DRIVE_CMD", ThetaMRef=0.5, SyncTick=7)
    bad.data[0] ^= 0xFF
    before = bytes(bad.data)
    assert restamp(bad, 100) is None and bytes(bad.data) == before, "a forwarder never repairs"
    sync = enc.encode("SYNC", Tick=7)
    before = bytes(sync.data)
    assert restamp(sync, 100) is None and bytes(sync.data) == before
