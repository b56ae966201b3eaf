"""The controller's outbox on the real Zenoh link (two ZenohBus sessions in this process): a
caught-up node sends each frame as its own sample; one that is behind (frames wait to be read)
sends its answers to the backlog together, in order; a bus without ``send_batch`` gets each frame
at once. And a ControllerNode fed a burst of sensor ticks answers every tick, in fewer samples."""

from __future__ import annotations

import threading
import time

import can
import pytest

from controller.core import ControllerCore
from controller.node import ControllerNode
from controller.outbox import Outbox
from emulator.drive import ENABLED
from protocol.frames import FrameChecker, FrameEncoder, message
from rig.testing.setup import LOOPBACK, free_port
from rig.zenoh_bus import ZenohBus
from tests.controller.sil import load_cfg

pytestmark = pytest.mark.timeout(60)
DRIVE_CMD = message("DRIVE_CMD").frame_id


@pytest.fixture
def link():
    endpoint = f"tcp/{LOOPBACK}:{free_port()}"
    rig = ZenohBus(channel="hil/outbox", endpoint=endpoint, side="rig", config=None,
                   connect_timeout_s=5.0)
    console = ZenohBus(channel="hil/outbox", endpoint=endpoint, config=None,
                       connect_timeout_s=5.0)  # waits until the rig side hears it
    assert rig._await_match(5.0), "the console's subscriber reaches the rig side"
    yield rig, console
    console.shutdown()
    rig.shutdown()


def _frames(n: int) -> list[can.Message]:
    return [can.Message(arbitration_id=0x101, data=bytes([i] * 8), is_extended_id=False)
            for i in range(n)]


def _drain(bus: ZenohBus, n: int, wait_s: float = 3.0) -> list[can.Message]:
    out, end = [], time.monotonic() + wait_s
    while len(out) < n and time.monotonic() < end:
        if (msg := bus.recv(0.05)) is not None:
            out.append(msg)
    return out


def _wait_queued(bus: ZenohBus, n: int) -> None:
    end = time.monotonic() + 3.0
    while bus.queued < n and time.monotonic() < end:
        time.sleep(0.005)
    assert bus.queued >= n


def test_a_caught_up_node_sends_each_frame_as_its_own_sample(link):
    rig, console = link
    box = Outbox(console)
    for msg in _frames(5):
        box.send(msg)
    got = _drain(rig, 5)
    assert [m.data[0] for m in got] == [0, 1, 2, 3, 4]
    assert rig.samples_received == 5 and box.batches == 0


def test_while_frames_wait_to_be_read_the_answers_go_as_one_sample_in_order(link):
    rig, console = link
    rig.send_batch(_frames(3))  # three frames the console has not read yet: it is behind
    _wait_queued(console, 3)
    box = Outbox(console, max_held=4)
    for msg in _frames(6):
        box.send(msg)  # the fourth reaches max_held and goes; two stay held
    assert box.batches == 1 and box.held_frames == 4
    box.caught_up()  # still behind: nothing sent
    assert box.batches == 1
    assert len(_drain(console, 3)) == 3
    box.caught_up()
    got = _drain(rig, 6)
    assert [m.data[0] for m in got] == [0, 1, 2, 3, 4, 5]
    assert rig.samples_received == 2 and box.batches == 2 and box.held_frames == 6


def test_a_bus_without_send_batch_gets_each_frame_at_once():
    sender = can.Bus(interface="virtual", channel="outbox-virtual")
    peer = can.Bus(interface="virtual", channel="outbox-virtual")
    try:
        box = Outbox(sender)
        for msg in _frames(3):
            box.send(msg)
        assert [peer.recv(0.5).data[0] for _ in range(3)] == [0, 1, 2]
    finally:
        sender.shutdown()
        peer.shutdown()


def test_a_node_fed_a_burst_of_ticks_answers_each_in_fewer_samples(link):
    """The rig side sends 200 ticks of sensors as fast as it can (the node falls behind): every
    tick gets its DRIVE_CMD, stamped with it, in order, and they come in fewer samples. The
    sensors never count as stale here: a held output (a loaded host pausing this test's sender
    for more than ``timing.sensor_stale_s``) would add a command of its own."""
    rig, console = link
    cfg = load_cfg(estimator__fit_runner="inline", timing__sensor_stale_s=10.0)
    node = ControllerNode(cfg, console, ControllerCore.from_config(cfg), reference=lambda: 0.0)
    node.commander.on_status(ENABLED)
    runner = threading.Thread(target=node.run, kwargs={"duration_s": 8.0}, daemon=True)
    runner.start()
    time.sleep(0.3)
    frames, ticks = FrameEncoder(), range(200)
    for tick in ticks:
        rig.send_batch([frames.encode("ENCODER", ThetaM=0.0, Tick=tick),
                        frames.encode("GAUGE", GaugeTorque=0.05, Tick=tick)])
    checker, stamps, end = FrameChecker(), [], time.monotonic() + 6.0
    while len(stamps) < len(ticks) and time.monotonic() < end:
        msg = rig.recv(0.05)
        if msg is not None and msg.arbitration_id == DRIVE_CMD:
            stamps.append(int(checker.check(msg).signals["SyncTick"]))
    node.stop()
    runner.join(5.0)
    assert node.stale_sends == 0
    assert stamps == list(ticks)
    assert checker.counts["ok"] == len(ticks)
    assert node.outbox.batches > 0
    assert rig.samples_received < len(ticks)
    print(f"\n{len(ticks)} answers in {rig.samples_received} samples "
          f"({node.outbox.batches} held, {node.outbox.held_frames} frames)")
