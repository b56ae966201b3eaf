"""Text summaries of running processes for the terminal."""

from __future__ import annotations

from typing import Any

from rich.console import Console
from rich.table import Table

from protocol.frames import choice_names

INCOMPLETE = 3
"""Exit status of ``hil run`` and ``hil sim`` for a run cut short (DESIGN §5): a process died,
Ctrl-C or SIGTERM; 0 every expectation holds, 1 one failed, 2 bad input."""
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
    """Expectations and key figures of a run, and where its folder is."""
    verdict = "INCOMPLETE" if body.get("cut_short") else (
        "PASSED" if body["passed"] else "FAILED")
    table = Table(title=f"{body['scenario']} ({body.get('mode', '')}): {verdict}")
    for col in ("metric", "op", "bound", "value", "ok"):
        table.add_column(col, justify="right")
    for x in body["expectations"]:
        value = "—" if x["value"] is None else f"{x['value']:.4g}"
        table.add_row(x["metric"], x["op"], f"{x['bound']:g}", value, "✔" if x["ok"] else "✘")
    console = Console()
    console.print(table)
    timing = body.get("timing", {})
    if "realtime_factor" in timing:
        console.print(f"real-time factor {timing['realtime_factor']:.0f}×, controller step "
                      f"p50 {timing['controller_step_p50_us']:.1f} µs, "
                      f"p99 {timing['controller_step_p99_us']:.1f} µs")
    for move in body.get("incomplete_moves", []):
        console.print(f"move at {move['start_s']:g} s not scored: {move['why']}")
    console.print(f"run folder: {folder}  (report: {folder}/report.html)", soft_wrap=True)
