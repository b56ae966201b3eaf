"""CI output of ``hil sim`` / ``hil run`` (rig.cli.summary, rig.runs.junit): ``--json`` alone on
stdout, ``--junit FILE`` with one testcase per expectation and an error case for a run cut short,
the run folder's line never wrapped."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

from hypothesis import given
from hypothesis import strategies as st

from rig.cli import summary
from rig.runs import junit
from tests.conftest import REPO

SHORT = """
[scenario]
name = "short"
description = "one move; a bound that holds, one that cannot, one on a metric not computed"
duration_s = 12.0

[config]
"plant.payload_kg" = 0.05
"link.forward_delay_s" = 0.46

[[moves]]
at_s = 1.0
to_rad = 0.5
duration_s = 0.4

[[expect]]
metric = "omega.lock_after_onset_s"
op = "<="
bound = 0.7

[[expect]]
metric = "omega.lock_error_pct"
op = "<"
bound = 0.0

[[expect]]
metric = "events.relock_after_onset_s_max"
op = "<="
bound = 1.0
"""
CUT = {"scenario": "paper-nominal", "mode": "hil", "passed": False, "cut_short": True,
       "reason": "the controller ended with exit status -9 (SIGKILL) 12.3 s into <it> & \"so\"",
       "expectations": [{"metric": "omega.lock_error_pct", "op": "<=", "bound": 0.3,
                         "value": 0.1, "ok": True},
                        {"metric": "tau.lock_error_pct", "op": "<=", "bound": 2.0,
                         "value": None, "ok": False, "why": "not computed: no lock"}],
       "incomplete_moves": [{"start_s": 23.0, "target_rad": 0.5,
                             "why": "the recorded trace ends before its window"}]}


def cases(root: ET.Element) -> dict[str, ET.Element]:
    return {c.get("name"): c for c in root.iter("testcase")}


def test_hil_sim_json_is_alone_on_stdout_and_junit_holds_each_expectation(tmp_path):
    """Run from a folder outside the checkout, with a run folder path longer than the 40
    columns the terminal claims: stdout is one JSON document, the junit file has the three
    expectations (two failing, with value and bound or why), the path is on one line."""
    (tmp_path / "short.toml").write_text(SHORT)
    runs = tmp_path / ("a-long-folder-name-for-run-folders-" * 3)
    proc = subprocess.run([sys.executable, "-m", "rig.cli.main", "sim", "short.toml", "--config",
                           str(REPO / "hil.toml"), "--runs", str(runs), "--json", "--junit",
                           "out.xml"], cwd=tmp_path, capture_output=True, text=True, timeout=120,
                          env={**os.environ, "COLUMNS": "40"})
    assert proc.returncode == 1, proc.stderr
    doc = json.loads(proc.stdout)
    folder = Path(doc["run_folder"])
    assert folder.is_absolute() and folder.parent == runs and (folder / "metrics.json").is_file()
    assert doc["report"] == str(folder / "report.html")
    assert (doc["passed"], doc["cut_short"], doc["mode"]) == (False, False, "sil")
    metrics = json.loads((folder / "metrics.json").read_text())
    assert [(x["metric"], x["value"], x["ok"]) for x in doc["expectations"]] == \
        [(x["metric"], x["value"], x["ok"]) for x in metrics["expectations"]]
    assert f"run folder: {folder}  (report: {folder}/report.html)" in proc.stderr.splitlines()
    root = ET.parse(tmp_path / "out.xml").getroot()
    suite = root.find("testsuite")
    assert (suite.get("tests"), suite.get("failures"), suite.get("errors")) == ("3", "2", "0")
    got = cases(root)
    assert set(got) == {"omega.lock_after_onset_s <= 0.7", "omega.lock_error_pct < 0",
                        "events.relock_after_onset_s_max <= 1"}
    assert {c.get("classname") for c in got.values()} == {"flexhil.short.sil"}
    assert got["omega.lock_after_onset_s <= 0.7"].find("failure") is None
    value = doc["expectations"][1]["value"]
    assert got["omega.lock_error_pct < 0"].find("failure").get("message") == \
        f"omega.lock_error_pct = {value:.6g}, expected < 0"
    assert "not computed" in got["events.relock_after_onset_s_max <= 1"].find(
        "failure").get("message")


def test_a_run_cut_short_is_an_error_case_naming_the_reason_and_the_unscored_moves(tmp_path,
                                                                                   capsys):
    code = summary.finish("run", CUT, tmp_path, str(tmp_path / "cut.xml"), as_json=True)
    assert code == summary.INCOMPLETE == 3
    out = capsys.readouterr()
    doc = json.loads(out.out)
    assert doc["cut_short"] and doc["reason"] == CUT["reason"] and doc["exit_code"] == 3
    assert doc["expectations"][1]["why"] == "not computed: no lock"
    assert "incomplete" in out.err and str(tmp_path) in out.err
    root = ET.parse(tmp_path / "cut.xml").getroot()
    suite = root.find("testsuite")
    assert (suite.get("tests"), suite.get("failures"), suite.get("errors")) == ("3", "1", "1")
    error = cases(root)[junit.RUN_CASE].find("error")
    assert error.get("message") == f"run cut short: {CUT['reason']}"
    assert "move at 23 s to 0.5 rad not scored: the recorded trace ends" in error.text
    assert "not computed: no lock" in cases(root)["tau.lock_error_pct <= 2"].find(
        "failure").get("message")


TEXT = st.text(st.characters(blacklist_categories=("Cs", "Cc", "Cn")), min_size=1)


@given(reason=TEXT, why=TEXT)
def test_any_reason_and_why_reach_the_ci_tool_as_written(reason, why):
    """Escaping is xml.etree's: markup in a reason or a why reads back unchanged."""
    body = {**CUT, "reason": reason,
            "expectations": [{**CUT["expectations"][1], "why": why}]}
    root = ET.fromstring(ET.tostring(junit.document(body, Path("/runs/x"))))
    got = cases(root)
    assert got[junit.RUN_CASE].find("error").get("message") == f"run cut short: {reason}"
    assert got["tau.lock_error_pct <= 2"].find("failure").text == why


def test_a_junit_file_in_a_missing_folder_is_refused_before_the_run(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "rig.cli.main", "sim", "paper-nominal",
                           "--runs", str(tmp_path), "--junit", str(tmp_path / "no" / "x.xml")],
                          cwd=REPO, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert proc.stderr.strip() == f"error: --junit {tmp_path / 'no' / 'x.xml'}: not a file in " \
                                  "an existing folder"
    assert not list(tmp_path.iterdir()), "no run folder: nothing was run"
