"""The controller under test (``controller.kind``): a user's Python controller in SIL and over
the bus, and an external controller process (not ``hil controller``) over the bus, each judged
with the same metrics; expectations on identification are skipped for controllers that report
none, and say so."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import pytest

from controller.under_test import PythonCore
from rig.process import stop_child
from rig.runs.metrics import NO_IDENTIFICATION
from tests.conftest import REPO, realtime

ONE_MOVE = Path(__file__).resolve().parents[2] / "controllers" / "one-move.toml"
PYTHON = ("controller.kind=python", "controller.factory=tests.controllers.fixed_smith:make")


class Locking:
    """A user controller that reports an omega lock at its third step, and the locked value
    from its fourth."""

    def __init__(self) -> None:
        self.n = 0

    def step(self, r_rad: float, theta_m_rad: float, gauge_nm: float) -> float:
        self.n += 1
        return r_rad

    def telemetry(self) -> dict:
        """The retuned model shows one step after its lock, as in flexhil's controller."""
        return {"omega_locked": self.n >= 3, "omega_hat": 11.5 if self.n > 3 else 11.0,
                "k_hat": 1.6}


def test_a_python_controller_s_lock_flags_become_lock_events():
    core = PythonCore(Locking())
    for _ in range(5):
        assert core.step(0.25, 0.0, 0.0) == 0.25
    assert core.lock_events == [{"kind": "omega", "tick": 2, "value": 11.5, "k": 1.6}]
    assert core.fill(0.5, 0.0, 0.0) == 0.25, "a filled tick's output is not sent: held"
    assert core.coast(2) == 0.25 and core.tick == 8
    row = dict(zip(core.TRACE_FIELDS, core.trace_row(), strict=True))
    assert row["omega_hat"] == 11.5 and math.isnan(row["tau_hat"])


def test_a_factory_that_does_not_load_is_one_line(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "rig.cli.main", "sim", str(ONE_MOVE), "--runs",
                           str(tmp_path), "--set", "controller.kind=python", "--set",
                           "controller.factory=no_such_module:make"],
                          cwd=REPO, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "controller.factory" in lines[0] and "no_such_module" in lines[0]


def _judged_as_non_identifying(result) -> None:
    """The expectation on identification is skipped, saying why; each tip expectation is judged
    on the one move the controller made (a skipped expectation holds too: passed alone does
    not tell them apart)."""
    assert result.passed, result.failed()
    assert result.body["identifies"] is False
    (move,) = result.body["moves"]
    judged = {x["metric"]: x["value"] for x in result.body["expectations"] if not x.get("skipped")}
    assert judged == pytest.approx({
        "moves.overshoot_pct_max": move["overshoot_pct"],
        "moves.settling_excess_s_max": move["settling_5pct_s"] - move["tau_truth_s"],
        "moves.steady_state_error_rad_max": abs(move["steady_state_error_rad"])}), judged
    skipped = [x for x in result.body["expectations"] if x.get("skipped")]
    assert [(x["metric"], x["skipped"]) for x in skipped] == [
        ("omega.lock_error_pct", NO_IDENTIFICATION)]


def test_a_python_controller_in_sil(hil_sil):
    _judged_as_non_identifying(hil_sil(ONE_MOVE, *PYTHON))


@pytest.mark.hil
@realtime("a real-time run over the bus and the link")
def test_a_python_controller_over_the_bus(hil_rig):
    result = hil_rig.run(ONE_MOVE, *PYTHON)
    _judged_as_non_identifying(result)
    assert (result.folder / "controller-1.csv").is_file()


@pytest.mark.hil
@realtime("a real-time run over the bus and the link")
def test_an_external_controller_process_over_the_bus(hil_config, tmp_path):
    setup = hil_config.with_sets("controller.kind=external")
    base = [sys.executable, "-m", "rig.cli.main", "run", str(ONE_MOVE), "--config",
            str(setup.path), *setup.set_args(), "--runs", str(tmp_path), "--json"]
    node = [sys.executable, "-m", "tests.controllers.external_node", "--config",
            str(setup.path), *hil_config.set_args()]
    run = subprocess.Popen(base, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                           text=True)
    external = subprocess.Popen(node, cwd=REPO)
    try:
        out, err = run.communicate(timeout=240)
    finally:
        for proc in (run, external):  # hil run stops its own processes on SIGTERM
            stop_child(proc, 20.0)
    assert run.returncode == 0, err[-3000:]
    assert "waiting up to" in err
    folder = next(tmp_path.glob("one-move-*"))
    assert not list(folder.glob("controller-*.csv")), "flexhil's controller was not started"
    from rig.records import jsondoc
    from rig.testing.setup import RunResult

    _judged_as_non_identifying(RunResult(jsondoc.read(folder / "metrics.json"), folder))


def test_flexhil_s_core_as_a_python_controller_scores_as_the_builtin_one(hil_sil):
    """The python path adds nothing and loses nothing: the builtin core behind step/telemetry
    gives the builtin run's figures, identification included (locks from its flags)."""
    wrapped = hil_sil(ONE_MOVE, "controller.kind=python",
                      "controller.factory=tests.controllers.wrapped_core:make").body
    builtin = hil_sil(ONE_MOVE).body
    assert wrapped["identifies"] and wrapped["summary"]["omega.lock_error_pct"] is not None
    figures = {k: v for k, v in builtin["summary"].items() if k != "sim.realtime_factor"}
    assert {k: wrapped["summary"][k] for k in figures} == figures
