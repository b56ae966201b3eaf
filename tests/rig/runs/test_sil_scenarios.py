"""SIL runs of the scenarios (``hil sim``): expectations, offset rejection, comparison runs."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rig import config, scenario
from rig.runs.sil import simulate
from tests.conftest import REPO

SIL_SCENARIOS = ("paper-nominal", "payload-change", "delay-jump", "gauge-drift",
                 "paper-tuning", "link-loss")
GOLDEN = Path(__file__).with_name("golden")
pytestmark = pytest.mark.timeout(300)


def stable(metrics):
    """metrics.json without what depends on the host: timing figures and real-time factors."""
    if isinstance(metrics, dict):
        return {k: stable(v) for k, v in metrics.items()
                if k != "timing" and "realtime_factor" not in k}
    if isinstance(metrics, list):
        return [stable(v) for v in metrics]
    return metrics


@pytest.mark.parametrize("name", SIL_SCENARIOS)
def test_hil_sim_meets_the_scenario_expectations(name, tmp_path):
    proc = subprocess.run([sys.executable, "-m", "rig.cli.main", "sim", name, "--runs",
                           str(tmp_path)], cwd=REPO, capture_output=True, text=True, timeout=280)
    print(proc.stdout)
    folder = next(tmp_path.glob(f"{name}-sil-*"))
    metrics = json.loads((folder / "metrics.json").read_text())
    assert proc.returncode == 0, [x for x in metrics["expectations"] if not x["ok"]]
    for artefact in ("report.html", "trace.csv", "tip.png", "estimates.png", "sentinels.png"):
        assert (folder / artefact).stat().st_size > 0
    if scenario.load(name).compare:
        assert metrics["comparison"]["summary"], "the [compare] run is reported beside it"
    # SIL is deterministic: the metrics equal the stored ones (regenerate them with
    # `python -m tests.rig.runs.golden` after a change that is meant to change behaviour)
    golden = json.loads((GOLDEN / f"{name}.json").read_text())
    assert stable(metrics) == golden


def tip_errors_10s_after_moves(overrides: dict) -> np.ndarray:
    scen = scenario.load("paper-nominal")
    result = simulate(scen.config(config.load(REPO / "hil.toml"), overrides), scen)
    t, tip = result.trace["t_s"], result.trace["theta_t_rad"]
    return np.array([tip[(t >= m.at_s + 9.5) & (t <= m.at_s + 10.5)].mean() - m.to_rad
                     for m in scen.moves])


def test_gauge_offset_is_rejected_on_the_linear_plant():
    """Offset 0 vs 0.5 N·m: the 10 s tip errors agree to 1e-4 rad (MATH §7: R(0) = 0)."""
    linear = {"motor.coulomb_nm": 0.0, "drive.friction_compensation": 0.0}
    e0 = tip_errors_10s_after_moves({**linear, "gauge.offset_nm": 0.0})
    e5 = tip_errors_10s_after_moves({**linear, "gauge.offset_nm": 0.5})
    print("tip errors [mrad]", e0 * 1e3, e5 * 1e3)
    assert np.max(np.abs(e0)) <= 1.5e-3
    assert np.max(np.abs(e5 - e0)) <= 1e-4


def test_gauge_offset_with_coulomb_friction_stays_within_stick_slip_scatter():
    """With friction the arm's stick-slip makes runs diverge chaotically, offset or not: the same
    comparison then agrees to 5e-4 rad (measured 2.3e-4), and each stays within 1.5e-3 rad."""
    e0 = tip_errors_10s_after_moves({"gauge.offset_nm": 0.0})
    e5 = tip_errors_10s_after_moves({"gauge.offset_nm": 0.5})
    print("tip errors [mrad]", e0 * 1e3, e5 * 1e3)
    assert max(np.max(np.abs(e0)), np.max(np.abs(e5))) <= 1.5e-3
    assert np.max(np.abs(e5 - e0)) <= 5e-4
