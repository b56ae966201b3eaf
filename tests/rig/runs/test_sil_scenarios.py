"""SIL runs of the scenarios (``hil sim``): expectations, figures near their references, offset
rejection, comparison runs."""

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


TOLERANCE = (  # (metric name ending, absolute, relative to the reference): first match wins
    ("overshoot_pct_all_max", 3.0, 0.05),  # the moves before identification included
    ("overshoot_pct_max", 0.5, 0.05),
    ("error_pct", 0.2, 0.0), ("error_pct_max", 0.5, 0.0),
    ("settling_excess_s_max", 0.1, 0.25),  # the paper's tuning rings: 5.8-6.6 s
    ("_s", 0.1, 0.0), ("_s_max", 0.1, 0.0),
    ("_rad_max", 1e-3, 0.5), ("ripple_growth_max", 1.0, 0.0),
)
"""How far each summary figure may lie from its reference (golden/<scenario>.json): about twice
its spread over five noise and link seeds (benchmarks/sil_spread.py), so that no bound hinges on
a last digit. Counts and absent figures (None) must match exactly. Bit for bit the same on every
host is tests/rig/runs/test_sil_determinism.py's claim."""


def tolerance(metric: str, reference: float) -> float:
    for end, absolute, relative in TOLERANCE:
        if metric.endswith(end):
            return absolute + relative * abs(reference)
    return 0.0


def assert_near_reference(summary: dict, reference: dict, what: str) -> None:
    """Every figure of ``reference`` is in ``summary``, within its tolerance."""
    far = {}
    for metric, ref in reference.items():
        value = summary.get(metric)
        if ref is None or value is None or isinstance(ref, bool):
            if value != ref:
                far[metric] = (value, ref)
        elif abs(value - ref) > tolerance(metric, ref):
            far[metric] = (value, ref, tolerance(metric, ref))
    assert not far, f"{what}: (value, reference[, tolerance]) {far}"


@pytest.mark.parametrize("name", SIL_SCENARIOS)
def test_hil_sim_meets_the_scenario_expectations(name, tmp_path):
    proc = subprocess.run([sys.executable, "-m", "rig.cli.main", "sim", name, "--runs",
                           str(tmp_path)], cwd=REPO, capture_output=True, text=True, timeout=280)
    print(proc.stdout)
    folder = next(tmp_path.glob(f"{name}-sil-*"))
    metrics = json.loads((folder / "metrics.json").read_text())
    assert proc.returncode == 0, [x for x in metrics["expectations"] if not x["ok"]]
    assert metrics["expectations"], "the scenario is judged"
    for artefact in ("report.html", "trace.csv", "tip.svg", "estimates.svg", "sentinels.svg"):
        assert (folder / artefact).stat().st_size > 0
    reference = json.loads((GOLDEN / f"{name}.json").read_text())
    assert_near_reference(metrics["summary"], reference["summary"], name)
    if scenario.load(name).compare:
        assert metrics["comparison"]["summary"], "the [compare] run is reported beside it"
        assert_near_reference(metrics["comparison"]["summary"],
                              reference["comparison"]["summary"], f"{name} [compare]")


def test_the_reference_check_catches_a_moved_figure():
    """A lock 0.2 s later, a tenfold steady-state error or a lost lock is caught."""
    reference = json.loads((GOLDEN / "paper-nominal.json").read_text())["summary"]
    assert_near_reference(dict(reference), reference, "itself")
    for metric, value in (("omega.lock_after_onset_s", reference["omega.lock_after_onset_s"]
                           + 0.2),
                          ("moves.steady_state_error_rad_max",
                           10 * reference["moves.steady_state_error_rad_max"]),
                          ("tau.lock_error_pct", None), ("safety.drive_faults", 1)):
        with pytest.raises(AssertionError):
            assert_near_reference({**reference, metric: value}, reference, metric)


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
