"""``hil identify FILE [--json]``: both estimators and sentinels offline on a recorded trace."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from rig import config
from rig.records.samples import load_trace

UNITS = {"omega": "rad/s", "k": "N·m/rad", "tau": "s", "mu": "s"}


def register(subparsers: Any, common: argparse.ArgumentParser) -> None:
    p = subparsers.add_parser("identify", parents=[common],
                              help="identify omega, k, tau, mu offline from a trace")
    p.add_argument("file", help="CSV (t, theta_ref, theta_m, gauge) or CAN log (.log/.asc/.blf)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--input-hold", choices=["zoh", "foh"], default=None,
                   help="how theta_ref was held between samples (default: estimator.input_hold)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from controller.identify import (  # here: every hil process imports this
        IdentifySettings,
        identify,
    )

    cfg = config.load(args.config, args.overrides)
    skipped: list[int] = []
    t, theta_ref, theta_m, gauge = load_trace(args.file, skipped)
    if skipped:
        shown = ", ".join(map(str, skipped[:5])) + (", ..." if len(skipped) > 5 else "")
        print(f"warning: {args.file}: skipped {len(skipped)} lines that are no CAN frames "
              f"(line {shown})", file=sys.stderr)
    overrides = {"input_hold": args.input_hold} if args.input_hold else {}
    result = identify(t, theta_ref, theta_m, gauge, IdentifySettings.from_config(cfg, **overrides))
    locks = {name: result[name] for name in UNITS}
    if args.json:
        print(json.dumps(locks))
    else:
        _print_table(locks, result.get("onset_s"), args.file)
    return 0


def _print_table(locks: dict[str, dict], onset_s: float | None, name: str) -> None:
    from rich.console import Console
    from rich.table import Table

    onset = "none" if onset_s is None else f"{onset_s:.3f} s"
    table = Table(title=f"{name}: motion onset {onset}")
    for col in ("parameter", "value", "unit", "converged at [s]"):
        table.add_column(col, justify="right")
    for key, lock in locks.items():
        value = "not converged" if lock["value"] is None else f"{lock['value']:.6g}"
        at = "-" if lock["converged_at"] is None else f"{lock['converged_at']:.3f}"
        table.add_row(key, value, UNITS[key], at)
    Console().print(table)
