"""A whole sweep (``hil sweep``): the cells of a scenario's grid, their jobs, the rows reused from
an earlier run into the same folder, the run on an engine, and the folder's results.csv,
sweep.json, maps and report.html, written whatever comes (Ctrl-C: the cells that ran).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from protocol.errors import ConfigError
from rig.records import jsondoc
from rig.scenario import KEYS, Scenario
from rig.sweep import grid, store
from rig.sweep.cell import FIGURES, CellJob
from rig.sweep.engine import Engine, run_jobs

MOVE_LIMIT_RAD = float(KEYS["moves.to_rad"].hi)  # type: ignore[arg-type]
DEFAULT_COMPARE = {"smith.adaptive": False}
"""The comparison variant of ``--compare`` for a scenario without a [compare] table."""


@dataclass
class Sweep:
    """What to sweep: the scenario, the configuration (with --set), the grid, the seeds, and the
    comparison's overrides (None: no comparison)."""

    scenario: Scenario
    base_cfg: dict[str, Any]
    axes: list[grid.Axis]
    seeds: int = 1
    compare: dict[str, Any] | None = None
    command: list[str] = field(default_factory=list)

    @property
    def figures(self) -> tuple[str, ...]:
        """The figures of every row: those the scenario's expectations name, then FIGURES."""
        named = [e.metric for e in self.scenario.expectations if e.applies("sil")]
        return tuple(f for f in dict.fromkeys((*named, *FIGURES)) if f != "sim.realtime_factor")

    @property
    def variants(self) -> dict[str, str]:
        """variant -> label."""
        out = {"main": "as configured"}
        if self.compare is not None:
            out["compare"] = ", ".join(f"{k} = {v}" for k, v in self.compare.items())
        return out

    def jobs(self, stable_ripple_rad: float) -> tuple[list[grid.Cell], list[CellJob]]:
        """Every cell and its job (configuration validated here: a bad grid value is an error
        before anything runs)."""
        scenario_cfg = self.scenario.config(self.base_cfg)
        if self.compare:
            try:
                self.scenario.config(self.base_cfg, self.compare)
            except ConfigError as err:
                raise ConfigError("--compare", err.key, err.value, err.rule) from None
        for axis in self.axes:
            for value in axis.values:
                if axis.key in grid.SCENARIO_AXES:
                    _check_scenario_value(axis.key, value)
                else:
                    _check_value(self.scenario, self.base_cfg, axis.key, value)
        text = self.scenario.path.read_text() if self.scenario.path else repr(self.scenario)
        cells = grid.cells(self.axes, self.seeds, self.compare is not None)
        jobs = []
        for i, cell in enumerate(cells):
            extra = cell.overrides(scenario_cfg, self.compare or {})
            try:
                cfg = self.scenario.config(self.base_cfg, extra)
            except ConfigError as err:
                raise ConfigError("--grid", err.key, err.value,
                                  f"{err.rule} (in the cell {dict(cell.values)})") from None
            jobs.append(CellJob(i, grid.cell_id(text, cfg, cell), cfg, _scaled(self.scenario, cell),
                                self.figures, stable_ripple_rad))
        return cells, jobs


def _check_value(scenario: Scenario, base: dict[str, Any], key: str, value: Any) -> None:
    """A grid value must be valid for its key alone (ConfigError naming --grid)."""
    try:
        scenario.config(base, {key: value})
    except ConfigError as err:
        if err.key == key:
            raise ConfigError("--grid", key, value, err.rule) from None
        raise


def _check_scenario_value(key: str, value: Any) -> None:
    lo, hi = grid.SCENARIO_AXES[key]
    if isinstance(value, bool) or not isinstance(value, int | float) or not lo <= value <= hi:
        raise ConfigError("--grid", key, value, f"must be a number in [{lo:g}, {hi:g}]")


def _scaled(scenario: Scenario, cell: grid.Cell) -> Scenario:
    """The scenario of a cell with a ``moves.scale`` value: every move's target scaled."""
    scale = dict(cell.values).get("moves.scale")
    if scale is None:
        return scenario
    moves = tuple(dataclasses.replace(m, to_rad=m.to_rad * scale) for m in scenario.moves)
    if any(abs(m.to_rad) > MOVE_LIMIT_RAD for m in moves):
        raise ConfigError("--grid", "moves.scale", scale,
                          f"takes a move beyond ±{MOVE_LIMIT_RAD:g} rad")
    return dataclasses.replace(scenario, moves=moves)


@dataclass
class Outcome:
    """The rows of a sweep and how it went."""

    rows: list[dict[str, Any]]
    complete: bool
    ran: int
    reused: int
    errors: int
    wall_s: float
    engine: str


def run(sweep: Sweep, folder: Path, engine: Engine, stable_ripple_rad: float,
        progress: Callable[[int, int], None], stop: Callable[[], bool],
        fresh: bool = False) -> Outcome:
    """Run ``sweep`` into ``folder`` (reusing the finished rows there unless ``fresh``); the
    table is complete (in cell order) when this returns, also after a stop."""
    cells, jobs = sweep.jobs(stable_ripple_rad)
    table = store.ResultsTable(folder, store.columns([a.key for a in sweep.axes],
                                                     sweep.figures))
    earlier = {} if fresh else table.finished()
    rows: list[dict[str, Any]] = []
    todo = []
    table.open()
    for cell, job in zip(cells, jobs, strict=True):
        if job.cell_id in earlier:
            row = _describe({**earlier[job.cell_id]}, cell, job.index)
            rows.append(row)
            table.append(row)
        else:
            todo.append(job)
    reused = len(rows)
    progress(len(rows), len(jobs))
    start = time.perf_counter()

    def on_row(row: dict[str, Any]) -> None:
        row = _describe(row, cells[row["index"]], row["index"])
        rows.append(row)
        table.append(row)
        progress(len(rows), len(jobs))

    complete = run_jobs(engine, todo, on_row, stop) if todo else True
    wall = time.perf_counter() - start
    table.close(rows)
    errors = sum(1 for r in rows if r.get("error"))
    return Outcome(sorted(rows, key=lambda r: r["index"]), complete and len(rows) == len(jobs),
                   len(rows) - reused, reused, errors, wall, engine.description)


def _describe(row: dict[str, Any], cell: grid.Cell, index: int) -> dict[str, Any]:
    """A row with its cell's index, variant, seed and grid values."""
    row.update(index=index, variant=cell.variant, seed=cell.seed, **dict(cell.values))
    return row


def write_summary(folder: Path, sweep: Sweep, outcome: Outcome) -> dict[str, Any]:
    """sweep.json: what was swept, on what, and how it went."""
    doc = {
        "scenario": sweep.scenario.name,
        "command": sweep.command,
        "axes": [{"key": a.key, "values": list(a.values)} for a in sweep.axes],
        "seeds": sweep.seeds,
        "variants": sweep.variants,
        "compare": sweep.compare,
        "engine": outcome.engine,
        "cells": len(outcome.rows),
        "ran": outcome.ran,
        "reused": outcome.reused,
        "errors": outcome.errors,
        "complete": outcome.complete,
        "wall_s": outcome.wall_s,
        "cells_per_s": outcome.ran / outcome.wall_s if outcome.wall_s > 0 else None,
        "shares": shares(outcome.rows, sweep.variants),
    }
    jsondoc.write(folder / "sweep.json", doc)
    return doc


def shares(rows: list[dict[str, Any]], variants: dict[str, str]) -> dict[str, dict[str, Any]]:
    """Per variant: cells run, passed, stable, errors."""
    out = {}
    for variant in variants:
        mine = [r for r in rows if r.get("variant") == variant]
        out[variant] = {"cells": len(mine), "passed": sum(bool(r.get("passed")) for r in mine),
                        "stable": sum(bool(r.get("stable")) for r in mine),
                        "errors": sum(1 for r in mine if r.get("error"))}
    return out
