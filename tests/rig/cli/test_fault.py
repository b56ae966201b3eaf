"""``hil fault``: values checked against their ranges, one-line errors, exit codes 2 and 1."""

from __future__ import annotations

import subprocess
import sys

import pytest
import zenoh

from protocol.faults import FaultValueError, parse_request
from protocol.sessions import session_config
from tests.conftest import REPO


def hil_fault(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "rig.cli.main", "fault", *args], cwd=REPO,
                          capture_output=True, text=True, timeout=60)


@pytest.mark.parametrize("args, value, frame_id", [
    (("delay", "0.8"), 0.8, None),
    (("delay", "0.8s"), 0.8, None),
    (("gauge-drift", "0.01/s"), 0.01, None),
    (("gauge-offset", "-0.05"), -0.05, None),
    (("corrupt", "0x181", "5"), 5.0, 0x181),
])
def test_values_parse_with_their_units(args, value, frame_id):
    assert parse_request(args[0], list(args[1:])) == (value, frame_id)


@pytest.mark.parametrize("args, message", [
    (("delay", "9"), "error: fault delay: delay_s = 9: must be in [0, 5]"),
    (("link-cut", "0"), "error: fault link-cut: cut_s = 0: must be in [0.001, 60]"),
    (("payload", "-1"), "error: fault payload: payload_kg = -1: must be in [0.001, 10]"),
    (("payload", "inf"), "error: fault payload: payload_kg = inf: not a number"),
    (("loss", "lots"), "error: fault loss: loss = lots: not a number; must be in [0, 1]"),
    (("corrupt", "0x999", "5"), "error: fault corrupt: frame_id = 0x999: must be a DBC frame id"),
    (("corrupt", "0x181", "0"), "error: fault corrupt: count = 0: must be a whole number in"),
])
def test_bad_values_name_the_field_and_its_range_and_exit_2(args, message):
    proc = hil_fault(*args)
    assert proc.returncode == 2
    assert proc.stderr.startswith(message), proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr


def test_parse_rejects_a_wrong_unit():
    with pytest.raises(FaultValueError, match="delay_s = 0.8kg"):
        parse_request("delay", ["0.8kg"])


def test_no_gateway_is_one_line_and_exit_1(port):
    proc = hil_fault("delay", "0.8", "--set", f"link.endpoint=tcp/127.0.0.1:{port - 20000}",
                     "--set", "link.connect_timeout_s=0.3")
    assert proc.returncode == 1
    assert proc.stderr.startswith("error: fault delay: no rig gateway reachable at tcp/127.0.0.1:")
    assert len(proc.stderr.strip().splitlines()) == 1


def test_missing_emulator_times_out_with_a_hint_and_exit_1(port):
    endpoint = f"tcp/127.0.0.1:{port - 20000}"
    hub = zenoh.open(session_config([endpoint], listen=True))   # a gateway stand-in
    try:
        proc = hil_fault("payload", "0.1", "--timeout", "0.5",
                         "--set", f"link.endpoint={endpoint}")
    finally:
        hub.close()
    assert proc.returncode == 1
    assert proc.stderr.strip() == (
        "error: fault payload: the emulator is not alive (no hil/bench1/alive/emulator within "
        "0.5 s; is `hil emulator --zenoh` running?)")
