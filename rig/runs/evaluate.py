"""A complete SIL run of a scenario: the run, its comparison run, metrics, plots and report."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from rig.runs import folder as runfolder
from rig.runs import metrics as M
from rig.runs import report
from rig.runs.sil import SimResult, simulate
from rig.scenario import Scenario


def evaluate(result: SimResult, scenario: Scenario, mode: str = "sil") -> dict[str, Any]:
    """metrics.json body of one SIL result: metrics, timing, summary figures, expectations."""
    body = M.compute(result.trace, result.locks, result.events, scenario, result.cfg,
                     result.restarts)
    steps = result.step_us
    body["timing"] = {"controller_step_p50_us": float(np.percentile(steps, 50)),
                      "controller_step_p99_us": float(np.percentile(steps, 99)),
                      "controller_step_max_us": float(steps.max()),
                      "realtime_factor": result.realtime_factor}
    figures = M.summary(body)
    figures["sim.realtime_factor"] = result.realtime_factor
    body["summary"] = figures
    body["expectations"] = M.check(scenario.expectations, figures, mode)
    body["passed"] = all(x["ok"] for x in body["expectations"])
    return body


def run(scenario: Scenario, base_cfg: dict[str, Any], root: Path = runfolder.RUNS,
        progress: Callable[[str, float], None] | None = None,
        compare: bool = True) -> tuple[dict[str, Any], Path]:
    """Run ``scenario`` (and its [compare] variant) in SIL, write the run folder."""
    cfg = scenario.config(base_cfg)
    main = simulate(cfg, scenario, (lambda f: progress("run", f)) if progress else None)
    body = {"mode": "sil", "description": scenario.description, **evaluate(main, scenario)}
    other = None
    if compare and scenario.compare:
        other = simulate(scenario.config(base_cfg, scenario.compare), scenario,
                         (lambda f: progress("comparison", f)) if progress else None)
        o = evaluate(other, scenario)
        body["comparison"] = {"label": _label(scenario.compare), "overrides": scenario.compare,
                              "summary": o["summary"], "moves": o["moves"],
                              "estimates": o["estimates"], "passed": o["passed"]}
    folder = runfolder.new_folder(scenario.name, "sil", root)
    runfolder.write_trace(folder / "trace.csv", main.trace)
    if other is not None:
        runfolder.write_trace(folder / "trace-comparison.csv", other.trace)
    label = _label(scenario.compare)
    deltas = (cfg["sentinel"]["omega"]["delta"], cfg["sentinel"]["tau"]["delta"])
    other_trace = other.trace if other is not None else None
    images = [report.plot_tip(folder / "tip.png", main.trace, other_trace, label,
                              body["outages"]),
              report.plot_estimates(folder / "estimates.png", main.trace),
              report.plot_sentinels(folder / "sentinels.png", main.trace, deltas)]
    adaptation = report.plot_adaptation(folder / "adaptation.png", main.trace, other_trace,
                                        label, report.adaptation_windows(main.events,
                                                                         body["moves"]))
    images += [adaptation] if adaptation else []
    runfolder.write_metrics(folder / "metrics.json", body)
    report.write_html(folder / "report.html", body, images)
    return body, folder


def _label(overrides: dict[str, Any]) -> str:
    return ", ".join(f"{k} = {v}" for k, v in overrides.items()) or "none"
