"""The emulator node on python-can's virtual backend (one process), and its fault hook."""

import threading

import numpy as np

from emulator.node import EmulatorNode, Fault
from protocol.bus import open_bus
from protocol.frames import FrameChecker
from rig import config


def test_node_on_virtual_bus_serves_ticks_and_applies_faults(tmp_path):
    cfg = config.load(overrides=["bus.interface=virtual", "bus.channel=test-virtual"])
    node_bus, peer = open_bus(cfg["bus"]), open_bus(cfg["bus"])
    node = EmulatorNode(cfg, node_bus, trace_path=tmp_path / "truth.csv")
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
