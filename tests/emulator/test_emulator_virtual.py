"""The emulator node on python-can's virtual backend (one process), and its fault hook."""

import threading
import time

import numpy as np

from emulator.faults import Fault
from emulator.node import EmulatorNode
from protocol.bus import open_bus
from protocol.frames import FrameChecker
from protocol.timing import TS_S
from rig import config


def test_node_on_virtual_bus_serves_ticks_and_applies_faults():
    cfg = config.load(overrides=["bus.interface=virtual", "bus.channel=test-virtual"])
    node_bus, peer = open_bus(cfg["bus"]), open_bus(cfg["bus"])
    rows = []
    node = EmulatorNode(cfg, node_bus, rows.append)
    applied = []
    node.on_fault = lambda fault, t: applied.append((fault.kind, t))
    node.inject(Fault("payload", 0.1))
    node.inject(Fault("corrupt", 3, frame_id=0x182))
    runner = threading.Thread(target=node.run, args=(1.0,))
    runner.start()
    checker, frames = FrameChecker(), []
    while True:
        frame = peer.recv(0.5)
        if frame is None and not runner.is_alive():
            break
        if frame is not None:
            frames.append(checker.check(frame))
    runner.join()
    node_bus.shutdown()
    peer.shutdown()
    names = [c.name for c in frames if c.accepted]
    assert names.count("SYNC") == 500 and names.count("ENCODER") == 500
    assert checker.counts["bad_crc"] == 3
    # the frame after three corrupted ones is 4 counts ahead: beyond max_delta = 3, a jump
    assert checker.counts["jump"] == 1 and names.count("GAUGE") == 496
    assert [kind for kind, _ in applied] == ["payload", "corrupt"]
    assert node.plant.params.payload_kg == 0.1
    ticks = [c.signals["Tick"] for c in frames if c.name == "SYNC"]
    assert np.all(np.diff(ticks) == 1)
    assert [row.tick for row in rows] == list(range(500)), "one ground-truth row a tick"
    assert rows[0].payload_kg == 0.1 and rows[-1].payload_kg == 0.1


def test_commands_are_judged_by_arrival_whatever_the_wall_clock_slew(monkeypatch):
    """Receive timestamps are wall time: a wall clock slewed 0.2 s ahead of the monotonic rig
    clock since the start (a VM here did that in 40 s) must not make a command that arrived in
    time look late."""
    import time

    import emulator.node as node_module

    cfg = config.load(overrides=["bus.interface=virtual", "bus.channel=test-slew"])
    bus = open_bus(cfg["bus"])
    try:
        node = EmulatorNode(cfg, bus)
        node.clock.start()
        slew = 0.2
        monkeypatch.setattr(node_module.time, "time", lambda: time.perf_counter() + 1e9 + slew)
        tick = 10
        arrived = node.clock.deadline(tick) + 1e9 + slew - 0.001  # 1 ms before the deadline
        node._commands.push(tick, tick, {"ThetaMRef": 0.1}, arrived)
        assert node._newest_command(tick) == {"ThetaMRef": 0.1}
    finally:
        bus.shutdown()


def test_a_reset_puts_the_rig_back_as_at_power_on_while_its_clock_goes_on():
    cfg = config.load(overrides=["bus.interface=virtual", "bus.channel=test-reset"])
    bus = open_bus(cfg["bus"])
    rows, resets = [], []
    node = EmulatorNode(cfg, bus, rows.append)
    node.on_reset = resets.append
    node.plant.reset(0.5)  # where an earlier run left the arm
    node.drive.envelope.implausible = 3
    node.inject(Fault("payload", 0.1))
    node.inject(Fault("gauge-offset", 0.3))
    runner = threading.Thread(target=node.run, args=(0.4,))
    try:
        runner.start()
        while len(rows) < 50:
            time.sleep(0.005)
        before = node.snapshot()
        node.request_reset()
        runner.join()
    finally:
        bus.shutdown()
    assert len(resets) == 1, "one reset, at the next tick"
    at = round(resets[0] / TS_S)  # the reset's tick (rows keep t_s rounded to the µs)
    assert rows[at].tick == at
    assert rows[at - 1].payload_kg == 0.1 and rows[at - 1].theta_m_rad > 0.01, "not at rest yet"
    assert node.plant.params.payload_kg == cfg["plant"]["payload_kg"] != 0.1
    assert node.gauge.offset_nm == cfg["gauge"]["offset_nm"] != 0.3
    assert abs(rows[-1].theta_m_rad) < 1e-6 and abs(rows[-1].theta_t_rad) < 1e-6
    assert [row.tick for row in rows] == list(range(200)), "the rig clock went on"
    after = node.snapshot(before)
    assert after["received"]["implausible"] == 0 and node.drive.envelope.implausible == 3, \
        "the drop counts carry on"
    assert after["marks"]["lateness"] == 200
    assert after["lateness"]["ticks"] == 200 - before["marks"]["lateness"]
