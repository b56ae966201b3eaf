"""A complete run of a scenario, in SIL (``hil sim``) or over the bus and link (``hil run``): the
run, its evaluation, and the run folder with ``metrics.json``, ``trace.csv``, the plots and
``report.html`` (DESIGN §5). Both write the same metrics, figures and report. The plotting and
the SIL numerics are imported when a run needs them: ``hil run`` starts its processes first.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from rig.process import Interrupts
from rig.records import jsondoc
from rig.records import trace as tracefile
from rig.runs import folder as run_folder
from rig.runs.evaluate import evaluate_hil, evaluate_sil
from rig.runs.orchestrator import Orchestrator, bus_log_path
from rig.runs.remote import RemoteRun
from rig.scenario import Scenario


def run_sil(scenario: Scenario, base_cfg: dict[str, Any], root: Path = run_folder.RUNS,
            progress: Callable[[str, float], None] | None = None, compare: bool = True,
            interrupts: Interrupts | None = None) -> tuple[dict[str, Any], Path]:
    """Run ``scenario`` (and its [compare] variant) in SIL; write and return its run folder.
    With ``interrupts``, a signal stops the simulation at its next tick: the run is then cut
    short and the comparison left out; the results are written whatever comes."""
    from rig.runs.report import write_report
    from rig.runs.sil import simulate

    cfg = scenario.config(base_cfg)
    stop = interrupts or (lambda: False)
    main = simulate(cfg, scenario, (lambda f: progress("run", f)) if progress else None,
                    stop=stop)
    body = {"mode": "sil", "description": scenario.description, **evaluate_sil(main, scenario)}
    other, label = None, _label(scenario.compare)
    if compare and scenario.compare and not (main.cut_short or stop()):
        other = simulate(scenario.config(base_cfg, scenario.compare), scenario,
                         (lambda f: progress("comparison", f)) if progress else None, stop=stop)
        other = None if other.cut_short else other
    if main.cut_short or stop():
        why = interrupts.interrupted if interrupts and interrupts.interrupted else "Ctrl-C"
        body.update(cut_short=True, reason=f"interrupted by {why}", passed=False)
    if other is not None:
        o = evaluate_sil(other, scenario)
        body["comparison"] = {"label": label, "overrides": scenario.compare,
                              "summary": o["summary"], "moves": o["moves"],
                              "estimates": o["estimates"], "passed": o["passed"]}
    folder = run_folder.new_folder(scenario.name, "sil", root)
    run_folder.describe(folder, cfg, scenario)
    tracefile.write(folder / "trace.csv", main.trace)
    if other is not None:
        tracefile.write(folder / "trace-comparison.csv", other.trace)
    jsondoc.write(folder / "metrics.json", body)
    write_report(folder, body, main.trace, cfg, other.trace if other else None, label)
    return body, folder


def run_hil(scenario: Scenario, base_cfg: dict[str, Any], config_path: str,
            overrides: list[str], root: Path = run_folder.RUNS,
            progress: Callable[[float], None] | None = None,
            on_orchestrator: Callable[[Orchestrator], None] | None = None,
            bus_log: str | None = None, remote: bool = False) -> tuple[dict[str, Any], Path]:
    """Run ``scenario`` over the bus and link in real time; write and return its run folder
    (what was recorded, also when the run was cut short). ``bus_log``: the bus log's name (its
    suffix is its format; a bare name goes in the run folder; default bus.log); ``remote``: the
    rig is a ``hil rig`` at ``link.endpoint`` (rig.runs.remote), not started here."""
    cfg = scenario.config(base_cfg)
    folder = run_folder.new_folder(scenario.name, "hil", root)
    run_folder.describe(folder, cfg, scenario)
    kind = RemoteRun if remote else Orchestrator
    orchestrator = kind(cfg, scenario, folder, config_path, overrides, progress,
                        bus_log=bus_log_path(folder, bus_log))
    if on_orchestrator:
        on_orchestrator(orchestrator)
    state = orchestrator.run()
    from rig.runs.report import write_html, write_report  # plotting loads once the rig is done
    jsondoc.write(folder / "run.json", state.as_json())
    body, trace = evaluate_hil(folder, cfg, scenario, state)
    jsondoc.write(folder / "metrics.json", body)
    if trace is not None:
        tracefile.write(folder / "trace.csv", trace)
        write_report(folder, body, trace, cfg)
    else:
        write_html(folder / "report.html", body, [])
    return body, folder


def _label(overrides: dict[str, Any]) -> str:
    return ", ".join(f"{k} = {v}" for k, v in overrides.items()) or "none"
