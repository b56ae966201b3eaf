"""This rig folder's tests, on flexhil's pytest plugin (fixtures ``hil_sil``, ``hil_rig``,
``hil_config``; marker ``realtime``). Scenario names come from ./scenarios/ first."""

from __future__ import annotations

import time

import pytest


def test_paper_nominal_in_sil(hil_sil):
    """The scenario meets its expectations in software-in-the-loop (seconds)."""
    result = hil_sil("paper-nominal")
    assert result.passed, result.failed()


@pytest.mark.realtime("a real-time run over the bus and the link on a shared host")
def test_paper_nominal_over_the_bus(hil_rig):
    """The same scenario over the CAN bus and the delayed Zenoh link, in real time (~1 min)."""
    result = hil_rig.run("paper-nominal")
    assert result.passed, result.failed()
    assert result.body["bus"]["lost_frames"] == 0


@pytest.mark.realtime("the tip must settle within a bounded time")
def test_the_tip_follows_a_reference(hil_rig):
    """Gateway, emulator and controller as processes: a reference sent over the link is taken
    up and the tip estimate gets there."""
    hil_rig.start()
    hil_rig.reference(0.2)
    end = time.monotonic() + 15.0
    while time.monotonic() < end:
        tel = hil_rig.telemetry()
        if tel["reference_rad"] == 0.2 and abs(tel["tip_estimate_rad"] - 0.2) < 0.02:
            break
        time.sleep(0.2)
    assert tel["reference_rad"] == 0.2
    assert abs(tel["tip_estimate_rad"] - 0.2) < 0.02, tel
    ack = hil_rig.fault("payload", 0.08)
    assert not ack.error, ack
