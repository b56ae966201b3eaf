"""A sweep cell whose evaluation raises (rig.sweep.cell): a real ``hil sweep`` on its local pool
with a metric that raises for one of its two cells records that error in the cell's row, one
line as a run's metrics.json gives it (rig.runs.guard), and goes on; the command exits 3."""

from __future__ import annotations

import csv
import os
import re
import subprocess
import sys
from pathlib import Path

from rig.cli.summary import INCOMPLETE
from tests.conftest import REPO
from tests.rig.runs import broken_metric

SHORT = Path(__file__).with_name("short-move.toml")


def test_a_cell_whose_metric_raises_records_the_error_and_the_sweep_goes_on(tmp_path):
    proc = subprocess.run([sys.executable, broken_metric.__file__, "sweep", str(SHORT),
                           "--grid", "smith.tau0_s=0.44,0.5", "--seeds", "1", "--workers", "1",
                           "--out", "out"], cwd=tmp_path, capture_output=True, text=True,
                          timeout=300, env={**os.environ, "PYTHONPATH": str(REPO)})
    assert proc.returncode == INCOMPLETE == 3, proc.stderr
    assert "Traceback" not in proc.stderr
    with (tmp_path / "out" / "results.csv").open(newline="") as fh:
        rows = {r["smith.tau0_s"]: r for r in csv.DictReader(fh)}
    assert set(rows) == {"0.44", "0.5"}
    assert re.fullmatch(rf"ZeroDivisionError: {broken_metric.BUG} \(at broken_metric\.py:\d+ "
                        r"in compute\)", rows["0.5"]["error"]), rows["0.5"]["error"]
    assert (rows["0.5"]["passed"], rows["0.5"]["moves.overshoot_pct_all_max"]) == ("false", "")
    assert rows["0.44"]["error"] == "" and float(rows["0.44"]["moves.overshoot_pct_all_max"]) >= 0
    assert "1 of 2 cells passed, 1 stable, 1 raised an error" in proc.stdout
