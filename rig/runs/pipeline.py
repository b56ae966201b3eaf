"""A complete run of a scenario, in SIL (``hil sim``) or over the bus and link (``hil run``): the
run, its evaluation, and the run folder with ``metrics.json``, ``trace.csv``, the plots and
``report.html`` (DESIGN §5). Both write the same metrics, figures and report. The plotting and
the SIL numerics are imported when a run needs them: ``hil run`` starts its processes first.

Once a run has started, an exception does not lose it: the simulation and the evaluation each
run in a guard (rig.runs.guard) that cuts the run short with the error, keeping what was written.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rig.process import Interrupts
from rig.records import jsondoc
from rig.records import trace as tracefile
from rig.records.html import REPORT
from rig.runs import folder as run_folder
from rig.runs.evaluate import evaluate_hil, evaluate_sil, hil_base, merge_hil
from rig.runs.guard import SIMULATION, RunRecord
from rig.runs.orchestrator import Orchestrator, RunState, bus_log_path
from rig.runs.remote import RemoteRun
from rig.scenario import Scenario

if TYPE_CHECKING:  # the SIL loop's numerics load only with a SIL run
    from rig.runs.sil import SimResult


def run_sil(scenario: Scenario, base_cfg: dict[str, Any], root: Path = run_folder.RUNS,
            progress: Callable[[str, float], None] | None = None, compare: bool = True,
            interrupts: Interrupts | None = None) -> tuple[dict[str, Any], Path]:
    """Run ``scenario`` (and its [compare] variant) in SIL; write and return its run folder.
    With ``interrupts``, a signal stops the simulation at its next tick: the run is then cut
    short and the comparison left out; the results are written whatever comes."""
    from rig.runs.sil import simulate

    cfg = scenario.config(base_cfg)
    stop = interrupts or (lambda: False)
    record = RunRecord({"scenario": scenario.name, "mode": "sil",
                        "description": scenario.description, "duration_s": scenario.duration_s},
                       lambda: _described(scenario, "sil", cfg, root))
    with record.guard(SIMULATION):
        main = simulate(cfg, scenario, _stage(progress, "run"), stop=stop)
    if record.failure is not None:
        return record.body, record.folder
    folder = record.folder
    with record.guard():
        tracefile.write(folder / tracefile.TRACE, main.trace)
        record.body.update(evaluate_sil(main, scenario))
        other = None
        if compare and scenario.compare and not (main.cut_short or stop()):
            other = _comparison(scenario, base_cfg, progress, stop)
        if main.cut_short or stop():
            why = interrupts.interrupted if interrupts and interrupts.interrupted else "Ctrl-C"
            record.body.update(cut_short=True, reason=f"interrupted by {why}", passed=False)
        _write_sil(record, main, other, scenario, cfg)
    return record.body, folder


def _comparison(scenario: Scenario, base_cfg: dict[str, Any],
                progress: Callable[[str, float], None] | None, stop: Callable[[], bool]
                ) -> SimResult | None:
    """The [compare] variant's simulation (None when it was cut short)."""
    from rig.runs.sil import simulate

    other = simulate(scenario.config(base_cfg, scenario.compare), scenario,
                     _stage(progress, "comparison"), stop=stop)
    return None if other.cut_short else other


def _write_sil(record: RunRecord, main: SimResult, other: SimResult | None, scenario: Scenario,
               cfg: dict[str, Any]) -> None:
    """The comparison's figures and trace, metrics.json and the report of a SIL run."""
    from rig.runs.report import write_report

    body, folder, label = record.body, record.folder, _label(scenario.compare)
    if other is not None:
        o = evaluate_sil(other, scenario)
        body["comparison"] = {"label": label, "overrides": scenario.compare,
                              "summary": o["summary"], "moves": o["moves"],
                              "estimates": o["estimates"], "passed": o["passed"]}
        tracefile.write(folder / tracefile.COMPARISON_TRACE, other.trace)
    jsondoc.write(folder / jsondoc.METRICS, body)
    write_report(folder, body, main.trace, cfg, other.trace if other else None, label)


def run_hil(scenario: Scenario, base_cfg: dict[str, Any], config_path: str,
            overrides: list[str], root: Path = run_folder.RUNS,
            progress: Callable[[float], None] | None = None,
            on_orchestrator: Callable[[Orchestrator], None] | None = None,
            bus_log: str | None = None, remote: bool = False) -> tuple[dict[str, Any], Path]:
    """Run ``scenario`` over the bus and link in real time; write and return its run folder
    (what was recorded, also when the run was cut short or its evaluation raised). ``bus_log``:
    the bus log's name (its suffix is its format; a bare name goes in the run folder; default
    bus.log); ``remote``: the rig is a ``hil rig`` at ``link.endpoint`` (rig.runs.remote), not
    started here."""
    cfg = scenario.config(base_cfg)
    folder = _described(scenario, "hil", cfg, root)
    kind = RemoteRun if remote else Orchestrator
    orchestrator = kind(cfg, scenario, folder, config_path, overrides, progress,
                        bus_log=bus_log_path(folder, bus_log))
    if on_orchestrator:
        on_orchestrator(orchestrator)
    state = orchestrator.run()
    record = RunRecord(hil_base(scenario, state), folder)
    with record.guard():
        _write_hil(record, cfg, scenario, state)
    return record.body, folder


def _write_hil(record: RunRecord, cfg: dict[str, Any], scenario: Scenario, state: RunState
               ) -> None:
    """run.json, the merged trace, metrics.json and the report of a HIL run, in that order."""
    from rig.runs.report import write_html, write_report  # plotting loads once the rig is done

    folder = record.folder
    jsondoc.write(folder / "run.json", state.as_json())
    merged = merge_hil(folder, cfg, scenario, state)
    if merged is not None:
        tracefile.write(folder / tracefile.TRACE, merged.trace)
    record.body.update(evaluate_hil(folder, cfg, scenario, state, merged))
    jsondoc.write(folder / jsondoc.METRICS, record.body)
    if merged is not None:
        write_report(folder, record.body, merged.trace, cfg)
    else:
        write_html(folder / REPORT, record.body, [])


def _described(scenario: Scenario, mode: str, cfg: dict[str, Any], root: Path) -> Path:
    """A new run folder that says what ran (rig.runs.folder)."""
    folder = run_folder.new_folder(scenario.name, mode, root)
    run_folder.describe(folder, cfg, scenario)
    return folder


def _stage(progress: Callable[[str, float], None] | None, stage: str
           ) -> Callable[[float], None] | None:
    return (lambda f: progress(stage, f)) if progress else None


def _label(overrides: dict[str, Any]) -> str:
    return ", ".join(f"{k} = {v}" for k, v in overrides.items()) or "none"
