"""flexhil's pytest plugin (rig.testing.plugin), as a user's rig folder uses it: the fixtures
from the installed entry point in a folder made by ``hil init``, and ``hil_rig`` driving live
processes over the link."""

from __future__ import annotations

import subprocess
import sys
import time

from rig.cli.main import main as hil_main
from tests.conftest import realtime


def test_the_example_of_a_new_rig_folder_runs_on_the_installed_plugin(tmp_path):
    assert hil_main(["init", str(tmp_path / "myrig")]) == 0
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                           "-k", "sil", "--junitxml", str(tmp_path / "out.xml")],
                          cwd=tmp_path / "myrig", capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-2000:]
    assert "1 passed" in proc.stdout
    assert "test_paper_nominal_in_sil" in (tmp_path / "out.xml").read_text()


def test_hil_config_gives_each_test_its_own_ports(hil_config, request):
    other = type(hil_config).for_folder(hil_config.folder)
    mine = hil_config.cfg
    assert mine["bus"]["port"] != other.cfg["bus"]["port"]
    assert mine["link"]["endpoint"] != other.cfg["link"]["endpoint"]
    assert hil_config.path.name == "hil.toml"


@realtime("the tip must get to its reference within a bounded time")
def test_hil_rig_drives_live_processes_over_the_link(hil_rig):
    hil_rig.start()
    hil_rig.reference(0.2)
    # the tip estimate θm − Γ̂/k̂ carries the gauge's offset: −χ/k at rest
    cfg = hil_rig.cfg
    at_rest = 0.2 - cfg["gauge"]["offset_nm"] / cfg["plant"]["stiffness_nm_per_rad"]
    end = time.monotonic() + 20.0
    tel = hil_rig.telemetry()
    while time.monotonic() < end and not (
            tel["reference_rad"] == 0.2 and abs(tel["tip_estimate_rad"] - at_rest) < 0.005):
        time.sleep(0.2)
        tel = hil_rig.telemetry()
    assert tel["reference_rad"] == 0.2
    assert abs(tel["tip_estimate_rad"] - at_rest) < 0.005, tel
    ack = hil_rig.fault("payload", 0.08)
    assert not ack.error and ack.by == "emulator", ack
    assert hil_rig.stop("controller") == 0


STALL_REPLAY_TEST = '''
from pathlib import Path

import rig.runs.pipeline as pipeline

STALLED = {"passed": True, "realtime": {"held": False, "tick_lateness_max_s": 1.5,
                                        "bound_s": 0.3}}
CLEAN = {"passed": True, "realtime": {"held": True, "tick_lateness_max_s": 0.02,
                                      "bound_s": 0.3}}


def played(monkeypatch, bodies):
    calls = []

    def run_hil(*args, **kwargs):
        calls.append(args)
        return bodies[min(len(calls), len(bodies)) - 1], Path(f"run-{len(calls)}")

    monkeypatch.setattr(pipeline, "run_hil", run_hil)
    return calls


def test_a_stalled_run_is_played_again(hil_rig, monkeypatch):
    calls = played(monkeypatch, [STALLED, CLEAN])
    result = hil_rig.run("paper-nominal", stall_replays=2)
    assert result.body is CLEAN and result.host_stall_s is None and len(calls) == 2


def test_replays_end_with_the_last_stalled_run(hil_rig, monkeypatch):
    calls = played(monkeypatch, [STALLED])
    result = hil_rig.run("paper-nominal", stall_replays=1)
    assert result.host_stall_s == 1.5 and len(calls) == 2


def test_without_replays_a_stalled_run_is_returned(hil_rig, monkeypatch):
    calls = played(monkeypatch, [STALLED, CLEAN])
    assert hil_rig.run("paper-nominal").host_stall_s == 1.5 and len(calls) == 1
'''


def test_a_run_the_host_stalled_is_played_again_and_the_summary_says_so(tmp_path):
    """hil_rig.run(stall_replays=N) plays a run again while its rig clock fell behind by more
    than the run absorbs (its metrics' "realtime"), and the terminal summary lists each replay
    (run_hil stands in here for the HIL run; rig.runs.metrics.realtime_held is tested apart)."""
    (tmp_path / "test_stall.py").write_text(STALL_REPLAY_TEST)
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                           "-p", "no:randomly", "test_stall.py"], cwd=tmp_path,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-2000:]
    section = proc.stdout.split("HIL runs played again after a host stall", 1)[1]
    replays = [line for line in section.splitlines() if "played again" in line]
    assert len(replays) == 2, section  # one in each of the first two tests
    assert all("fell 1.50 s behind real time" in line for line in replays)
