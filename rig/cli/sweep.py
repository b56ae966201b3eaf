"""hil sweep SCENARIO --grid KEY=V1,V2 [--grid ...]: the scenario in SIL once per cell of the
grid (and seed, and variant with --compare), on a local pool or a Dask cluster, into a sweep
folder: results.csv, sweep.json, map-*.png, report.html.

Exit status: 0 every cell ran (its verdict is in the table), 2 bad input, 3 incomplete (stopped,
or a cell raised an error: its row says which).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from protocol.errors import MISSING, ConfigError
from rig import config, scenario
from rig.cli import inputs
from rig.cli.summary import INCOMPLETE
from rig.process import Interrupts

SWEEPS = Path("sweeps")


def register(subparsers: Any, common: argparse.ArgumentParser) -> None:
    p = subparsers.add_parser("sweep", parents=[common], help="robustness maps: SIL over a grid",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("scenario", help="scenario name (scenarios/NAME.toml) or file")
    p.add_argument("--grid", action="append", default=[], metavar="KEY=VALUES",
                   help="an axis: KEY=V1,V2,... or KEY=start:stop:count, KEY a hil.toml key "
                        "or moves.scale (every move's target times this); repeatable; default "
                        "the scenario's [sweep.grid]")
    p.add_argument("--seeds", type=int, default=None, metavar="N",
                   help="runs per cell, seed k adding k to gauge.seed and link.seed "
                        "(default the scenario's [sweep] seeds, else 1)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=None, metavar="N",
                       help="local worker processes (default sweep.workers: one per core)")
    where.add_argument("--scheduler", default=None, metavar="ADDRESS",
                       help="run the cells on this Dask scheduler, e.g. tcp://host:8786")
    p.add_argument("--compare", nargs="*", default=None, metavar="KEY=VALUE",
                   help="run every cell also with these overrides (none given: the scenario's "
                        "[compare], else smith.adaptive=false) and draw both")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="sweep folder (default sweeps/<scenario>-<time>); a rerun into the same "
                        "folder reuses the cells that finished")
    p.add_argument("--fresh", action="store_true", help="rerun every cell (reuse none)")
    p.add_argument("--no-expectations", action="store_true",
                   help="sweep a scenario without expectations (passed: the run completed)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from rig.sweep import grid
    from rig.sweep.sweep import Sweep

    cfg, scen, origins = inputs.load(args, "sil")
    axes = [grid.parse_axis(item) for item in args.grid] or list(scen.sweep_axes)
    if not axes:
        raise ConfigError("--grid", "KEY=VALUES", MISSING, f"scenario {scen.name} has no "
                          "[sweep.grid]: give at least one --grid KEY=V1,V2,...")
    seeds = scen.sweep_seeds if args.seeds is None else args.seeds
    if not 1 <= seeds <= 1000:
        raise ConfigError("--seeds", "N", seeds, "must be in [1, 1000]")
    if args.workers is not None and not 1 <= args.workers <= 4096:
        raise ConfigError("--workers", "N", args.workers, "must be in [1, 4096]")
    sweep = Sweep(scen, cfg, axes, seeds, _compare(args.compare, scen), sys.argv[:])
    stamp = time.strftime("%Y%m%d-%H%M%S")
    folder = Path(args.out) if args.out else SWEEPS / f"{scen.name}-{stamp}"
    _check_folder(folder)
    inputs.tell(origins)
    return _run(sweep, folder, cfg, args)


def _compare(items: list[str] | None, scen: scenario.Scenario) -> dict[str, Any] | None:
    from rig.sweep.sweep import DEFAULT_COMPARE

    if items is None:
        return (dict(scen.compare) or dict(DEFAULT_COMPARE)) if scen.sweep_compare else None
    if items:
        try:
            return dict(config.parse_override(item) for item in items)
        except ConfigError as err:
            raise ConfigError("--compare", err.key, err.value, err.rule) from None
    return dict(scen.compare) or dict(DEFAULT_COMPARE)


def _check_folder(folder: Path) -> None:
    if folder.exists() and not folder.is_dir():
        raise ConfigError("--out", "DIR", str(folder), "is a file, not a folder")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ConfigError("--out", "DIR", str(folder), f"cannot be made ({err.strerror})") from None


def _run(sweep: Any, folder: Path, cfg: dict[str, Any], args: argparse.Namespace) -> int:
    from rig.sweep import maps, report
    from rig.sweep.engine import open_engine
    from rig.sweep.sweep import run as run_sweep
    from rig.sweep.sweep import write_summary

    s = cfg["sweep"]
    interrupts = Interrupts()
    with open_engine(args.workers or s["workers"] or None, args.scheduler,
                     s["scheduler_timeout_s"]) as engine:
        inputs.tell(f"sweep of {sweep.scenario.name}: {engine.description}")
        with _Progress() as progress:
            outcome = run_sweep(sweep, folder, engine, s["stable_ripple_rad"], progress,
                                interrupts, args.fresh)
    summary = write_summary(folder, sweep, outcome)
    pngs = maps.draw(folder, outcome.rows, sweep.axes, sweep.figures, sweep.variants)
    report.write(folder, sweep, outcome, summary, pngs)
    _print(summary, outcome, folder)
    return 0 if outcome.complete and not outcome.errors else INCOMPLETE


class _Progress:
    """A progress bar of cells on stderr (rich), with the rate and the time left."""

    def __enter__(self) -> _Progress:
        from rich.console import Console
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        self._bar = Progress(TextColumn("cells"), BarColumn(), MofNCompleteColumn(),
                             TimeElapsedColumn(), TextColumn("left"), TimeRemainingColumn(),
                             console=Console(stderr=True), transient=False)
        self._bar.__enter__()
        self._task = self._bar.add_task("cells", total=None)
        return self

    def __call__(self, done: int, total: int) -> None:
        self._bar.update(self._task, completed=done, total=total)

    def __exit__(self, *exc: object) -> None:
        self._bar.__exit__(None, None, None)


def _print(summary: dict[str, Any], outcome: Any, folder: Path) -> None:
    for variant, share in summary["shares"].items():
        label = summary["variants"][variant]
        print(f"{variant} ({label}): {share['passed']} of {share['cells']} cells passed, "
              f"{share['stable']} stable, {share['errors']} raised an error")
    rate = summary["cells_per_s"]
    print(f"{outcome.ran} cells run, {outcome.reused} reused, in {outcome.wall_s:.1f} s"
          + (f" ({rate:.2f} cells/s)" if rate else "") + f" on {outcome.engine}")
    if not outcome.complete:
        print("INCOMPLETE: stopped before every cell ran; results.csv holds those that did")
    folder = folder.resolve()
    print(f"sweep folder: {folder}  (report: {folder / 'report.html'})", flush=True)
