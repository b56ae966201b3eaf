"""One cell of a sweep, run where an executor puts it (a local process or a Dask worker): a SIL
run of the scenario with the cell's configuration, reduced to one results row.

:func:`run_cell` is a plain top-level function of plain, picklable arguments, so the local pool
and a Dask cluster call the same code; its row depends only on its arguments (timing columns and
the worker's name aside).
"""

from __future__ import annotations

import math
import os
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from rig.runs.guard import one_line
from rig.scenario import Scenario

FIGURES = (
    "moves.overshoot_pct_max", "moves.overshoot_pct_all_max", "moves.settling_excess_s_max",
    "moves.final_ripple_rad_max", "moves.steady_state_error_rad_max", "events.ripple_growth_max",
    "omega.lock_after_onset_s", "omega.lock_error_pct", "tau.lock_after_onset_s",
    "tau.lock_error_pct", "safety.drive_faults",
)
"""The figures every results row holds (rig.scenario.METRICS), besides those the scenario's
expectations name."""
TIMING = ("worker", "wall_s", "realtime_factor")
"""Columns that depend on where and when a cell ran, not on what it computed."""
STOPPED = "stopped: the sweep was stopped while this cell ran"


def _never() -> bool:
    return False


stop_requested: Callable[[], bool] = _never
"""Polled by a running cell at every tick: a local pool's processes set it to the sweep's stop
event (rig.sweep.engine), so a stopped sweep does not wait for its running cells."""


@dataclass(frozen=True)
class CellJob:
    """What a worker needs to run one cell: its index and id, the effective configuration (the
    scenario's, the cell's overrides and seeds applied, validated) and the scenario."""

    index: int
    cell_id: str
    cfg: dict[str, Any]
    scenario: Scenario
    figures: tuple[str, ...]
    stable_ripple_rad: float


def run_cell(job: CellJob) -> dict[str, Any]:
    """The results row of ``job``: passed, stable, its figures, or the error it raised (one
    line with the traceback's last frame, as a run's metrics.json gives it: rig.runs.guard),
    the worker that ran it and the wall time [s]."""
    from rig.runs.evaluate import evaluate_sil
    from rig.runs.sil import simulate

    start = time.perf_counter()
    row: dict[str, Any] = {"index": job.index, "cell_id": job.cell_id, "error": ""}
    try:
        result = simulate(job.cfg, job.scenario, stop=stop_requested)
        if result.cut_short:
            row.update(passed=False, stable=False, error=STOPPED)
            return row
        body = evaluate_sil(result, job.scenario)
        figures = {**body["summary"], "safety.drive_faults": body["safety"]["drive_faults"]}
        row.update({name: _number(figures.get(name)) for name in job.figures})
        row["passed"] = bool(body["passed"])
        row["stable"] = is_stable(figures, job.stable_ripple_rad)
        row["realtime_factor"] = result.realtime_factor
    except Exception as err:  # a failing cell is recorded, the sweep goes on
        row.update(passed=False, stable=False, error=one_line(err))
    row["worker"] = f"{socket.gethostname()}:{os.getpid()}"
    row["wall_s"] = time.perf_counter() - start
    return row


def is_stable(figures: dict[str, Any], ripple_rad: float) -> bool:
    """A run whose tip came to rest after every move (final ripple within ``ripple_rad``) and
    whose drive never faulted."""
    ripple = figures.get("moves.final_ripple_rad_max")
    faults = figures.get("safety.drive_faults") or 0
    return ripple is not None and math.isfinite(ripple) and ripple <= ripple_rad and faults == 0


def _number(value: Any) -> float | None:
    return None if value is None else float(value)
