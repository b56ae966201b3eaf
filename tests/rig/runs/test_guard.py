"""A run is never lost to an exception (rig.runs.guard): a real ``hil sim`` whose metric raises,
or whose controller does, and the end of a run whose table, JUnit file and --json summary raise,
all keep their run folder with metrics.json cut short with the error and its reason, the
traceback in logs/evaluate.log, one line on stderr naming that log, and exit 3."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

from rig.cli import summary
from rig.records import html, jsondoc, logs
from rig.records import trace as tracefile
from rig.runs import junit
from tests.conftest import REPO
from tests.rig.runs import broken_metric

BROKEN = Path(broken_metric.__file__)
SHORT = """
[scenario]
name = "short"
description = "one 0.2 rad move, 3 s"
duration_s = 3.0

[[moves]]
at_s = 0.5
to_rad = 0.2
duration_s = 0.4

[[expect]]
metric = "moves.overshoot_pct_all_max"
op = "<="
bound = 10.0
"""
TRACEBACK = "Traceback (most recent call last):"


def _hil(tmp_path: Path, *args: str, hil: list[str] | None = None
         ) -> subprocess.CompletedProcess:
    """``hil sim short.toml ARGS`` from a folder outside the checkout (``hil``: the command)."""
    (tmp_path / "short.toml").write_text(SHORT)
    return subprocess.run([*(hil or [sys.executable, "-m", "rig.cli.main"]), "sim", "short.toml",
                           "--runs", "runs", *args], cwd=tmp_path, capture_output=True,
                          text=True, timeout=120,
                          env={**os.environ, "PYTHONPATH": str(REPO)})


def _folder(tmp_path: Path) -> Path:
    (folder,) = (tmp_path / "runs").iterdir()
    return folder.resolve()


def _told(stderr: str, folder: Path) -> str:
    """The one line of ``stderr`` naming the evaluation log of ``folder``; none holds a
    traceback."""
    log = folder / logs.EVALUATE_LOG
    naming = [line for line in stderr.splitlines() if str(log) in line]
    assert len(naming) == 1 and TRACEBACK not in stderr, stderr
    return naming[0]


def _cut_short(folder: Path, stage: str, error: str) -> dict:
    """metrics.json of ``folder``: cut short by ``error`` (a regular expression of the one
    line) in ``stage``, its traceback in the log it names, a report saying so."""
    body = jsondoc.read(folder / jsondoc.METRICS)
    assert (body["cut_short"], body["passed"]) == (True, False)
    assert re.fullmatch(error, body["error"]), body["error"]
    assert body["reason"] == f"{stage} failed: {body['error']}"
    assert body["error_log"] == logs.EVALUATE_LOG
    text = (folder / logs.EVALUATE_LOG).read_text()
    assert f"{stage} failed:\n{TRACEBACK}" in text and body["error"].split(" (at ")[0] in text
    report = (folder / html.REPORT).read_text()
    assert "INCOMPLETE" in report and html.e(body["reason"]) in report
    return body


def test_a_metric_that_raises_cuts_the_run_short_with_its_traceback_logged(tmp_path):
    """The metric raises in a real ``hil sim`` process: its trace stays, metrics.json, JUnit and
    --json say why, stderr has the one line, exit 3."""
    proc = _hil(tmp_path, "--junit", "out.xml", "--json", hil=[sys.executable, str(BROKEN)])
    assert proc.returncode == summary.INCOMPLETE == 3, proc.stderr
    folder = _folder(tmp_path)
    body = _cut_short(folder, "evaluation",
                      rf"ZeroDivisionError: {broken_metric.BUG} \(at broken_metric\.py:\d+ "
                      r"in compute\)")
    assert "in compute\n    raise ZeroDivisionError(BUG)" in (
        folder / logs.EVALUATE_LOG).read_text()
    assert _told(proc.stderr, folder) == (f"error: {body['reason']}; traceback in "
                                          f"{folder / logs.EVALUATE_LOG}")
    assert len(tracefile.read(folder / tracefile.TRACE)["t_s"]) == 1500, "what was written stays"
    doc = json.loads(proc.stdout)
    assert (doc["exit_code"], doc["cut_short"], doc["reason"]) == (3, True, body["reason"])
    assert (doc["error"], doc["error_log"]) == (body["error"], str(folder / logs.EVALUATE_LOG))
    error = ET.parse(tmp_path / "out.xml").getroot().find(f".//testcase[@name='{junit.RUN_CASE}']"
                                                          "/error")
    assert error.get("message") == f"run cut short: {body['reason']}"
    assert f"traceback in {folder / logs.EVALUATE_LOG}" in error.text


def test_a_controller_that_raises_cuts_the_simulation_short(tmp_path):
    """The Python controller under test raises at its first step: nothing was simulated, the
    run folder still says why."""
    proc = _hil(tmp_path, "--set", "controller.kind=python",
                "--set", "controller.factory=tests.controllers.raising:make")
    assert proc.returncode == 3, proc.stderr
    folder = _folder(tmp_path)
    body = _cut_short(folder, "simulation",
                      r"ZeroDivisionError: the controller under test divided by zero \(at "
                      r"raising\.py:\d+ in step\)")
    assert _told(proc.stderr, folder).startswith(f"error: {body['reason']}; traceback in ")
    assert not (folder / tracefile.TRACE).exists() and (folder / "config.toml").is_file()


def test_a_table_junit_and_summary_that_raise_end_the_run_not_the_command(tmp_path, capsys):
    """An expectation whose value is not a number: the table, the JUnit file and the --json
    summary cannot format it. The first error is the run's; the JUnit file and the summary are
    written without the expectations, saying why the run is incomplete."""
    body = {"scenario": "short", "mode": "sil", "passed": False, "cut_short": False,
            "expectations": [{"metric": "moves.overshoot_pct_all_max", "op": "<=",
                              "bound": 10.0, "value": "n/a", "ok": False}]}
    summary.print_run_summary(body, tmp_path)
    code = summary.finish("sim", body, tmp_path, str(tmp_path / "out.xml"), as_json=True)
    assert code == 3
    out = capsys.readouterr()
    folder = tmp_path.resolve()
    saved = _cut_short(folder, "printing the summary",
                       r"ValueError: Unknown format code 'g' for object of type 'str' \(at "
                       r"summary\.py:\d+ in _print_table\)")
    assert _told(out.err, folder) == f"error: {saved['reason']}; traceback in " \
                                     f"{folder / logs.EVALUATE_LOG}"
    assert f"run folder: {folder}  (report: {folder / html.REPORT})" in out.out
    text = (folder / logs.EVALUATE_LOG).read_text()
    assert [line.split(" ", 2)[2] for line in text.splitlines() if "failed:" in line] == [
        "printing the summary failed:", "writing the JUnit file failed:",
        "writing the --json summary failed:"]
    doc = json.loads(out.out[out.out.index("{"):])
    assert (doc["exit_code"], doc["reason"], doc["expectations"]) == (3, saved["reason"], [])
    cases = ET.parse(tmp_path / "out.xml").getroot().findall(".//testcase")
    assert [c.get("name") for c in cases] == [junit.RUN_CASE]


def test_a_test_of_a_run_cut_short_by_an_exception_says_why(hil_sil, tmp_path):
    """The plugin's ``assert result.passed, result.failed()`` names the reason and the log."""
    (tmp_path / "short.toml").write_text(SHORT)
    result = hil_sil(tmp_path / "short.toml", "controller.kind=python",
                     "controller.factory=tests.controllers.raising:make")
    assert not result.passed
    assert result.failed() == [{"metric": "run", "ok": False, "why": (
        f"cut short: {result.body['reason']}; traceback in "
        f"{result.folder / logs.EVALUATE_LOG}")}]
    assert result.body["reason"].startswith("simulation failed: ZeroDivisionError: ")
