"""A sweep's ``report.html``: what was swept and how it went, the shares of cells that passed
and were stable per variant, every map embedded, the cells that raised an error, links to the
folder's files."""

from __future__ import annotations

import shlex
from pathlib import Path
from typing import Any

from rig.records import html
from rig.sweep.maps import fold_note
from rig.sweep.sweep import Outcome, Sweep

ERRORS_SHOWN = 20


def write(folder: Path, sweep: Sweep, outcome: Outcome, summary: dict[str, Any],
          maps: list[Path]) -> Path:
    """Write ``folder``/report.html."""
    state = "complete" if outcome.complete else "INCOMPLETE (stopped: the cells that ran)"
    grid_desc = " × ".join(f"{a.key} ({len(a.values)})" for a in sweep.axes)
    parts = [
        f"<h1>Sweep of {html.e(sweep.scenario.name)}: {state}</h1>",
        f"<p>{html.e(sweep.scenario.description)}</p>",
        f"<p>Grid {html.e(grid_desc)}, {sweep.seeds} seed(s), {len(sweep.variants)} "
        f"variant(s); maps show the {html.e(fold_note(sweep.axes))}.</p>",
        html.table("Cells", ["variant", "label", "cells", "passed", "stable", "errors"],
                   [[v, sweep.variants[v], s["cells"], s["passed"], s["stable"], s["errors"]]
                    for v, s in summary["shares"].items()]),
        html.table("Run", ["what", "value"],
                   [["engine", outcome.engine], ["cells run", outcome.ran],
                    ["cells reused from an earlier run", outcome.reused],
                    ["wall time [s]", outcome.wall_s],
                    ["cells per second", summary["cells_per_s"]],
                    ["command", shlex.join(sweep.command)]]),
        *map(html.figure, maps),
        _errors(outcome.rows),
        _files(folder),
    ]
    return html.write_page(folder / "report.html", f"sweep {sweep.scenario.name}", parts)


def _errors(rows: list[dict[str, Any]]) -> str:
    failed = [r for r in rows if r.get("error")]
    if not failed:
        return ""
    shown = [[r["index"], r["variant"], r["seed"], r["error"]] for r in failed[:ERRORS_SHOWN]]
    more = f" (first {ERRORS_SHOWN} of {len(failed)})" if len(failed) > ERRORS_SHOWN else ""
    return html.table(f"Cells that raised an error{more}", ["index", "variant", "seed", "error"],
                      shown)


def _files(folder: Path) -> str:
    names = sorted(p.name for p in folder.iterdir() if p.is_file() and p.name != "report.html")
    items = "".join(f'<li><a href="{html.href(n)}">{html.e(n)}</a></li>' for n in names)
    return f"<h2>Files of this sweep</h2><ul>{items}</ul>"
