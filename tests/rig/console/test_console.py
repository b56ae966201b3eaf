"""``hil console`` in a pseudo-terminal: keys reach the rig, the screen shows live values."""

from __future__ import annotations

import json
import sys
import time

import numpy as np
import pexpect
import pytest

from rig.records import tickcsv
from tests.conftest import REPO, realtime

pytestmark = pytest.mark.timeout(180)


def pump(console: pexpect.spawn, seconds: float) -> None:
    """Keep reading the console's screen output for ``seconds`` (a full pty would block it)."""
    console.expect([pexpect.TIMEOUT, pexpect.EOF], timeout=seconds)


def wait_for_payload(console: pexpect.spawn, truth_csv, payload_kg: float,
                     timeout_s: float) -> None:
    """Until the emulator's ground truth shows ``payload_kg`` (its trace is flushed often)."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        lines = truth_csv.read_text().splitlines()
        if len(lines) > 1 and lines[-1].split(",")[9] == str(payload_kg):
            return
        pump(console, 0.5)
    pytest.fail(f"the payload fault never reached the emulator within {timeout_s} s")


@realtime("the live screen must show the controller alive and ENABLED within the run")
def test_console_keys_reach_the_rig_and_the_screen_shows_live_values(nodes, tmp_path):
    nodes.start("gateway", "--quiet", "--summary", str(tmp_path / "gateway.json"))
    nodes.start("emulator", "--quiet", "--zenoh", "--trace", str(tmp_path / "truth.csv"))
    nodes.start("controller", "--quiet", "--trace", str(tmp_path / "ctl.csv"))
    capture = tmp_path / "console-screen.txt"
    console = pexpect.spawn(sys.executable, ["-m", "rig.cli.main", "console", "--capture",
                                             str(capture), "--set", f"bus.port={nodes.port}",
                                             "--set", f"link.endpoint={nodes.endpoint}"],
                            cwd=str(REPO), dimensions=(50, 160), encoding="utf-8", timeout=30)
    try:
        console.expect("controller telemetry")
        console.send("k")
        pump(console, 3)
        console.send("p")
        console.send("d")
        wait_for_payload(console, tmp_path / "truth.csv", 0.08, timeout_s=30)
        pump(console, 4)
        console.send("q")
        console.expect(pexpect.EOF, timeout=20)
    finally:
        console.close(force=True)
        nodes.stop_all()
    screen = capture.read_text()
    print(screen)
    assert "tip reference r = +0.100 rad" in screen
    assert "payload 0.08 kg" in screen and "forward delay 0.56 s" in screen
    assert "controller" in screen and "alive" in screen and "ENABLED" in screen
    assert "applied by the emulator" in screen and "applied by the gateway" in screen
    omega_row = next(line for line in screen.splitlines() if "ω̂" in line)
    assert "rad/s" in omega_row, omega_row
    truth = tickcsv.read(tmp_path / "truth.csv")
    assert np.isclose(truth["payload_kg"][-1], 0.08)
    ctl = tickcsv.read(tmp_path / "ctl.csv")
    assert np.isclose(ctl["reference_rad"][-1], 0.1)
    gateway = json.loads((tmp_path / "gateway.json").read_text())
    assert gateway["link"]["forward_delay_s"] == pytest.approx(0.56)


def test_a_scripted_console_waits_for_the_controller_and_says_so(nodes):
    """Started by hand before the controller, ``hil console --script`` does not play the
    scenario to nobody: it waits, says what for, and plays once the controller is alive."""
    nodes.start("gateway")
    nodes.start("emulator", "--zenoh", alive=False)
    console = nodes.start("console", "--script", "paper-nominal", alive=False)
    log = nodes.log("console")
    end = time.monotonic() + 30
    while "waiting for the controller" not in log.read_text() and time.monotonic() < end:
        assert console.poll() is None, log.read_text()
        time.sleep(0.2)
    said = log.read_text()
    assert "waiting for the controller (hil/bench1/alive/controller)" in said, said
    assert "hil controller" in said and "--after none" in said, said
    assert not nodes.alive("console", 1.0), "it played before the controller"
    nodes.start("controller")
    nodes.wait_alive("console", console, 30.0)
