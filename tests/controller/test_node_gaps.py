"""Sensor ticks that never reach the controller process (controller.node): short gaps are filled
with interpolated sensors so the estimators keep the plant's time axis; coasting over them
instead shifts every later sample and biases τ. The node runs on a real python-can bus
(virtual: nobody listens); the loop around it is the SIL plant with the link delay."""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from typing import Any

import can
import numpy as np
import pytest

import controller.gaps as gaps_module
from controller.core import ControllerCore
from controller.node import ControllerNode
from emulator.drive import ENABLED
from emulator.plant import FlexibleLinkPlant, PlantParams
from emulator.sensors import Encoder, GaugeAmplifier
from protocol.timing import TS_S as TS
from tests.controller.sil import load_cfg

TAU_LINK_S = 0.46
GAP_EVERY, GAP_TICKS = 40, 5  # one 10 ms hole in the sensor stream every 80 ms


def run_node(channel: str, seconds: float, reference: Callable[[int], Callable[[], Any]],
             sensed: Callable[[int], bool] = lambda k: True, set_point0: float = 0.0
             ) -> ControllerNode:
    """A real ControllerNode (virtual bus, inline fits) closing the loop around the SIL plant
    through a TAU_LINK_S delay line that starts full of ``set_point0`` [rad]; at tick k its
    reference is ``reference(k)`` and it gets that tick's sensors when ``sensed(k)``."""
    cfg = load_cfg(estimator__fit_runner="inline")
    plant = FlexibleLinkPlant(PlantParams.from_config(cfg), TS)
    plant.reset()
    enc, gauge = Encoder.from_config(cfg), GaugeAmplifier.from_config(cfg)
    bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    node = ControllerNode(cfg, bus, ControllerCore.from_config(cfg), reference=lambda: None)
    node.commander.on_status(ENABLED)  # the drive applies its set points
    line: deque[float] = deque([set_point0] * (1 + round(TAU_LINK_S / TS)))
    try:
        for k in range(round(seconds / TS)):
            node.reference = reference(k)
            if sensed(k):
                node._step(k, enc.read(plant.theta_m), gauge.read(plant.gauge_torque)[0], 0.0)
            held = node.core.hold()
            line.append(0.0 if held != held else held)
            plant.step(line.popleft())
            gauge.advance(TS)
    finally:
        node.fits.close()
        bus.shutdown()
    return node


def first_tau_lock(monkeypatch: pytest.MonkeyPatch, max_fill_ticks: int) -> tuple[float, int]:
    monkeypatch.setattr(gaps_module, "MAX_FILL_TICKS", max_fill_ticks)
    node = run_node("gaps", 3.0, lambda k: (lambda: 0.5) if k * TS >= 0.2 else (lambda: 0.0),
                    sensed=lambda k: k % GAP_EVERY >= GAP_TICKS or k < GAP_EVERY)
    lock = next(e for e in node.core.lock_events if e["kind"] == "tau")
    return lock["value"], node.gaps.filled


def test_filled_gaps_keep_tau_on_the_round_trip(monkeypatch) -> None:
    round_trip = (round(TAU_LINK_S / TS) + 1) * TS
    tau, filled = first_tau_lock(monkeypatch, max_fill_ticks=50)
    assert filled > 0
    assert tau == pytest.approx(round_trip, rel=5e-3)
    tau_coasted, _ = first_tau_lock(monkeypatch, max_fill_ticks=0)
    print(f"\nτ lock: filled {tau:.4f} s, coasted {tau_coasted:.4f} s, round trip {round_trip} s")
    assert abs(tau_coasted - round_trip) > 3 * abs(tau - round_trip), "what filling prevents"
    assert np.isfinite(tau_coasted)


def test_without_a_reference_yet_the_arm_is_held_where_it_is() -> None:
    """A restarted controller finds the arm at 0.5 rad before the operator's reference reaches
    it: it holds the arm there (with r = 0 it would drive it towards 0)."""
    held = {}
    for name, reference in (("none", lambda: None), ("zero", lambda: 0.0)):
        cfg = load_cfg(estimator__fit_runner="inline")
        bus = can.Bus(interface="virtual", channel="no-ref", receive_own_messages=False)
        node = ControllerNode(cfg, bus, ControllerCore.from_config(cfg), reference=reference)
        node.commander.on_status(ENABLED)  # the drive applies its set points
        try:
            for k in range(200):
                node._step(k, 0.5, 0.0, 0.0)
        finally:
            node.fits.close()
            bus.shutdown()
        held[name] = node.core.hold()
    assert held["none"] == pytest.approx(0.5, abs=1e-6)
    assert held["zero"] < 0.4  # on its way to 0 by the take-over's blend (0.4 s for 0.5 rad)


def test_the_first_reference_taking_over_the_hold_is_not_an_operator_move() -> None:
    """Before the first operator reference the node holds the arm where it found it, while the
    arm settles from a set point before (2 mrad); neither that nor the reference's arrival is
    an operator move (it would start an identification, and the real move 2.3 s later would
    not be a new maneuver)."""
    move_tick, takeover_tick = round(3.3 / TS), round(1.0 / TS)  # after one round trip

    def reference(k: int) -> Callable[[], Any]:
        r = None if k < takeover_tick else 0.0 if k < move_tick else 0.5
        return lambda: r

    node = run_node("take-over", 6.0, reference, set_point0=0.002)  # the arm settles 2 mrad
    starts = [e["tick"] for e in node.core.restart_events]
    assert starts and all(t >= move_tick for t in starts), starts
    locked = {e["kind"] for e in node.core.lock_events if e["tick"] > move_tick}
    assert locked == {"omega", "tau"}


def test_a_first_reference_that_is_a_move_is_identified() -> None:
    """A console whose first reference is already a move (the interactive one publishes only
    on a key press): the take-over is that move, blended in (r leaves the deadband a tick
    after it starts), and it is identified."""
    move_tick = round(1.0 / TS)

    def reference(k: int) -> Callable[[], Any]:
        r = None if k < move_tick else 0.5
        return lambda: r

    node = run_node("first-move", 3.5, reference)
    assert [e["tick"] for e in node.core.restart_events] == [move_tick + 1]
    assert {e["kind"] for e in node.core.lock_events} == {"omega", "tau"}
