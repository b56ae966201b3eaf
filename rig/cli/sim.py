"""``hil sim SCENARIO``: software-in-the-loop run in one process, writing a run folder."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from rig.cli import inputs, summary
from rig.cli.run import add_ci_options
from rig.process import Interrupts


def register(subparsers: Any, common: argparse.ArgumentParser) -> None:
    p = subparsers.add_parser("sim", parents=[common], help="software-in-the-loop run")
    p.add_argument("scenario", nargs="?", default="paper-nominal",
                   help="scenario name (scenarios/NAME.toml) or file (default paper-nominal)")
    p.add_argument("--runs", default="runs", metavar="DIR", help="where run folders go")
    p.add_argument("--no-expectations", action="store_true",
                   help="run a scenario without expectations (it passes when it completes)")
    p.add_argument("--no-compare", action="store_true", help="skip the [compare] run")
    add_ci_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    summary.check_junit(args.junit)
    cfg, scen, origins = inputs.load(args, "sil")

    def progress(stage: str, fraction: float) -> None:
        print(f"\r{scen.name} {stage}: {fraction * 100:5.1f} %", end="", file=sys.stderr,
              flush=True)

    from rig.runs.pipeline import run_sil

    inputs.tell(origins)
    with summary.stdout_for_json(args.json):
        body, folder = run_sil(scen, cfg, Path(args.runs), progress, not args.no_compare,
                               Interrupts())
        print("", file=sys.stderr)
        summary.print_run_summary(body, folder)
    return summary.finish("sim", body, folder, args.junit, args.json)
