"""The gateway's down-link and up-link timing (rig.link.gateway, rig.link.downlink), driven on
plain numbers through a gateway on a virtual bus."""

from __future__ import annotations

import can
import pytest

from protocol.frames import FrameEncoder

TS = 0.002


def gateway_at_rest():
    from rig import config
    from rig.link.gateway import Gateway
    from tests.conftest import REPO

    cfg = config.load(REPO / "hil.toml")
    bus = can.Bus(interface="virtual", channel="stamps-unit", receive_own_messages=False)
    return Gateway(cfg, bus, session=None), bus, cfg["link"]["forward_delay_s"]


def releases(line) -> list[tuple[float, int]]:
    """(due time, frame id) of everything in ``line``."""
    out = []
    while (release := line.next_release()) is not None:
        out += [(due, frame.arbitration_id) for due, frame in line.pop_released(release)]
    return out


def test_a_heartbeat_between_late_commands_does_not_hold_them_back() -> None:
    from rig.link.playout import RELEASE_AFTER_DEADLINE_S

    gw, bus, delay = gateway_at_rest()
    try:
        for tick in range(100):
            gw.rig_clock.heard(tick, 10.0 + tick * TS + 50e-6)
        enc = FrameEncoder()
        late = 0.020  # the controller answers 20 ms after each tick
        for tick in range(80, 90):
            now = 10.0 + tick * TS + late
            gw.downlink.push([enc.encode("DRIVE_CMD", SyncTick=tick)], now)
            if tick == 84:
                gw.downlink.push([enc.encode("HEARTBEAT_CONTROLLER", NodeState=1)], now)
        got = releases(gw.forward)
    finally:
        bus.shutdown()
    cmds = [t for t, frame_id in got if frame_id == 0x101]
    expected = [10.0 + k * TS + 50e-6 + RELEASE_AFTER_DEADLINE_S + delay for k in range(80, 90)]
    assert cmds == pytest.approx(expected, abs=1e-9)
    beat = next(t for t, frame_id in got if frame_id != 0x101)
    assert beat == pytest.approx(expected[4], abs=1e-9), "rides with the command before it"


def test_one_ticks_frames_go_up_as_one_group() -> None:
    from rig.link.gateway import UP_GATHER_S

    gw, bus, _ = gateway_at_rest()
    try:
        line = gw.back
        for i, t in enumerate((5.0, 5.00007, 5.00014, 5.002, 5.00207)):
            line.push(t, i)
        assert line.group_end(UP_GATHER_S) == pytest.approx(5.00014)
        assert gw._up_group_due() == pytest.approx(5.00014 + UP_GATHER_S)
        assert line.pop_due(5.00014) == [0, 1, 2]
        assert gw._up_group_due() == pytest.approx(5.00207 + UP_GATHER_S)
    finally:
        bus.shutdown()


def test_frames_leave_early_and_commands_are_restamped_only_when_the_rig_clock_is_known() -> None:
    """Without SYNCs heard, a DRIVE_CMD keeps its stamp and leaves when it is due (the drive takes
    it at once); with them it leaves playout_lead_s early, stamped with the tick it is due at, and
    so does a heartbeat riding with it (else it would hold the commands after it back)."""
    from protocol.frames import FrameChecker

    gw, bus, delay = gateway_at_rest()
    try:
        enc, checker = FrameEncoder(), FrameChecker()
        gw.downlink.push([enc.encode("DRIVE_CMD", SyncTick=7)], 1.0)
        assert gw.forward.next_release() == pytest.approx(1.0 + delay), "no rig clock: not early"
        gw.forward.pop_released(10.0)
        for tick in range(100):
            gw.rig_clock.heard(tick, 20.0 + tick * TS)
        gw.downlink.push([enc.encode("DRIVE_CMD", SyncTick=95)], 20.0 + 95 * TS + 0.003)
        release = gw.forward.next_release()
        [(due, frame)] = gw.forward.pop_released(30.0)
        assert release == pytest.approx(due - gw.lead_s) and gw.lead_s > 0
        checked = checker.check(frame)
        assert checked.verdict == "ok"
        assert checked.signals["SyncTick"] == 95 + round(delay / TS) + 1
        now = 20.0 + 96 * TS + 0.003
        gw.downlink.push([enc.encode("HEARTBEAT_CONTROLLER", NodeState=1)], now)
        gw.downlink.push([enc.encode("DRIVE_CMD", SyncTick=96)], now)
        releases = [gw.forward.next_release()]
        [(beat_due, _)] = gw.forward.pop_released(releases[0])
        assert releases[0] == pytest.approx(beat_due - gw.lead_s)
        assert gw.forward.next_release() == pytest.approx(beat_due + TS - gw.lead_s)
    finally:
        bus.shutdown()
