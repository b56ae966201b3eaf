"""Text summaries of running processes for the terminal, and the end of ``hil run`` / ``hil sim``:
the summary table, ``--junit FILE`` and ``--json`` (the summary as one JSON document on stdout,
everything else on stderr)."""

from __future__ import annotations

import contextlib
import json
import math
import os
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.table import Table

from protocol.errors import InputError
from protocol.frames import choice_names
from rig.records import html
from rig.runs.guard import RunRecord, told
from rig.runs.metrics import stall_told, verdict_mark

INCOMPLETE = 3
"""Exit status of ``hil run`` and ``hil sim`` for a run cut short (DESIGN §5): a process died,
Ctrl-C or SIGTERM, or an exception in its simulation or evaluation (rig.runs.guard); 0 every
expectation holds, 1 one failed, 2 bad input."""
_STATES = choice_names("DRIVE_STATUS", "State")
_FAULTS = choice_names("DRIVE_STATUS", "FaultCode")


def format_emulator_line(snap: dict[str, Any]) -> str:
    """One line per second: time, frames sent, frames received/dropped, lateness, drive state."""
    sent = snap["sent"]
    late = snap["lateness"]
    return (f"t={snap['t_s']:7.2f}s  sent SYNC {sent.get('SYNC', 0)} ENC {sent.get('ENCODER', 0)}"
            f" GAUGE {sent.get('GAUGE', 0)}  rx ok {snap['received'].get('ok', 0)}"
            f" dropped {snap['dropped']}  late {late['late_ticks']}"
            f" p99 {late['p99_us']:.0f}us  drive {_STATES[snap['drive_state']]}"
            f"/{_FAULTS[snap['fault_code']]}")


def print_emulator_summary(snap: dict[str, Any]) -> None:
    """Final table of an emulator run."""
    table = Table(title=f"emulator: {snap['t_s']:.2f} s of rig time")
    table.add_column("figure")
    table.add_column("value", justify="right")
    for name, count in sorted(snap["sent"].items()):
        table.add_row(f"sent {name}", str(count))
    for verdict, count in sorted(snap["received"].items()):
        table.add_row(f"received {verdict}", str(count))
    table.add_row("lost frames (counter gaps)", str(snap["lost_frames"]))
    late = snap["lateness"]
    table.add_row("tick lateness p50 / p99 / max",
                  f"{late['p50_us']:.0f} / {late['p99_us']:.0f} / {late['max_us']:.0f} us")
    table.add_row("late ticks", f"{late['late_ticks']} of {late['ticks']}")
    table.add_row("drive", f"{_STATES[snap['drive_state']]} / {_FAULTS[snap['fault_code']]}")
    Console().print(table)


def print_run_summary(body: dict[str, Any], folder: Any) -> None:
    """Expectations and key figures of a run, and where its folder is. A table that raises cuts
    the run short as its evaluation would (rig.runs.guard); the folder's line is printed anyway."""
    folder = Path(folder)
    with RunRecord(body, folder).guard("printing the summary"):
        _print_table(body)
    folder = folder.resolve()  # one plain line, never wrapped: a CI log greps it
    print(f"run folder: {folder}  (report: {folder / html.REPORT})", flush=True)


def _print_table(body: dict[str, Any]) -> None:
    """The verdict and the expectations' table, the real-time factor, the moves not scored."""
    verdict = "INCOMPLETE" if body.get("cut_short") else (
        "PASSED" if body["passed"] else "FAILED")
    table = Table(title=f"{body['scenario']} ({body.get('mode', '')}): {verdict}")
    for col in ("metric", "op", "bound", "value", "ok"):
        table.add_column(col, justify="right")
    for x in body["expectations"]:
        value = "—" if x["value"] is None else f"{x['value']:.4g}"
        table.add_row(x["metric"], x["op"], f"{x['bound']:g}", value, verdict_mark(x))
    console = Console()
    console.print(table)
    timing = body.get("timing", {})
    if "realtime_factor" in timing:
        console.print(f"real-time factor {timing['realtime_factor']:.0f}×, controller step "
                      f"p50 {timing['controller_step_p50_us']:.1f} µs, "
                      f"p99 {timing['controller_step_p99_us']:.1f} µs")
    for move in body.get("incomplete_moves", []):
        console.print(f"move at {move['start_s']:g} s not scored: {move['why']}")
    stall = stall_told(body.get("realtime", {}))
    if stall:
        console.print(f"{stall} (link.playout_lead_s, timing.watchdog_s): the host decided this "
                      "run as much as the controller; play it again on a quieter host")


def check_junit(path: str | None) -> None:
    """InputError unless ``--junit FILE`` can be written (checked before a run starts)."""
    if path is None:
        return
    target = Path(path)
    if target.is_dir() or not target.resolve().parent.is_dir():
        raise InputError(f"--junit {path}: not a file in an existing folder")
    if not os.access(target.resolve().parent, os.W_OK) or (
            target.exists() and not os.access(target, os.W_OK)):
        raise InputError(f"--junit {path}: not writable")


@contextlib.contextmanager
def stdout_for_json(on: bool) -> Iterator[None]:
    """With ``--json`` stdout is kept for the one JSON document: the table, the progress and
    every other line printed meanwhile go to stderr."""
    if not on:
        yield
        return
    with contextlib.redirect_stdout(sys.stderr):
        yield


def finish(command: str, body: dict[str, Any], folder: Path, junit: str | None,
           as_json: bool) -> int:
    """The end of ``hil run`` / ``hil sim``: the JUnit file, the JSON summary, one line on
    stderr when the run is incomplete, the exit status (:func:`exit_code`). Writing the JUnit
    file or the summary is guarded as the run's evaluation is (rig.runs.guard)."""
    from rig.runs import junit as junit_xml

    folder = Path(folder)
    record = RunRecord(body, folder)
    if junit is not None:
        _written(record, "writing the JUnit file",
                 lambda b: junit_xml.write(Path(junit), b, folder.resolve()))
    document: list[str] = []
    if as_json:
        _written(record, "writing the --json summary", lambda b: document.append(
            json.dumps(run_json(b, folder, exit_code(b)), indent=1)))
    code = exit_code(body)
    if code == INCOMPLETE:
        print(incomplete_line(command, body, folder), file=sys.stderr, flush=True)
    if document:
        print(document[-1], flush=True)
    return code


def exit_code(body: dict[str, Any]) -> int:
    """0 every expectation holds, 1 one failed, INCOMPLETE the run was cut short (a process
    died, a signal, an exception)."""
    return INCOMPLETE if body.get("cut_short") else (0 if body["passed"] else 1)


def incomplete_line(command: str, body: dict[str, Any], folder: Path) -> str:
    """The one line on stderr of a run cut short: the error and its traceback's log, or why it
    was cut short and where its records are."""
    if body.get("error"):
        log = body.get("error_log")
        return told(body["reason"], Path(folder).resolve() / log if log else None)
    return (f"hil {command}: incomplete ({body.get('reason', 'cut short')}); what was "
            f"recorded is in {folder}")


def _written(record: RunRecord, stage: str, write: Callable[[dict[str, Any]], object]) -> None:
    """``write(body)``; when that raises (the error is then the run's), once more without the
    expectations, so the document still says why the run is incomplete."""
    with record.guard(stage):
        write(record.body)
        return
    with record.guard(stage):
        write({**record.body, "expectations": []})


def run_json(body: dict[str, Any], folder: Path, code: int) -> dict[str, Any]:
    """The ``--json`` summary of a run."""
    folder = Path(folder).resolve()
    doc = {"passed": bool(body.get("passed")), "cut_short": bool(body.get("cut_short")),
           "reason": body.get("reason"), "exit_code": code, "scenario": body["scenario"],
           "mode": body.get("mode"), "run_folder": str(folder),
           "report": str(folder / html.REPORT),
           "expectations": [{"metric": x["metric"], "op": x["op"], "bound": x["bound"],
                             "value": _finite(x["value"]), "ok": x["ok"],
                             **{k: x[k] for k in ("why", "skipped") if k in x}}
                            for x in body.get("expectations", [])]}
    if body.get("incomplete_moves"):
        doc["incomplete_moves"] = body["incomplete_moves"]
    if body.get("error"):
        doc["error"] = body["error"]
        doc["error_log"] = str(folder / body["error_log"]) if body.get("error_log") else None
    return doc


def _finite(value: Any) -> float | None:
    """A value as strict JSON takes it (an uncomputed or non-finite value is null)."""
    if value is None or not math.isfinite(float(value)):
        return None
    return float(value)
