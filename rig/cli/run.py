"""``hil run [SCENARIO]``: a HIL run over the real bus and link, writing a run folder."""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path
from typing import Any

from protocol.security import LinkSecurity
from rig import config
from rig.cli import inputs
from rig.cli.summary import INCOMPLETE, print_run_summary


def register(subparsers: Any, common: argparse.ArgumentParser) -> None:
    p = subparsers.add_parser("run", parents=[common],
                              help="HIL run of a scenario over the bus and the Zenoh link")
    p.add_argument("scenario", nargs="?", default="paper-nominal",
                   help="scenario name (scenarios/NAME.toml) or file (default paper-nominal)")
    p.add_argument("--runs", default="runs", metavar="DIR", help="where run folders go")
    p.add_argument("--no-expectations", action="store_true",
                   help="run a scenario without expectations (it passes when it completes)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from rich.progress import Progress

    from rig.runs.pipeline import run_hil

    cfg, scen, origins = inputs.load(args, "hil")
    run_cfg = scen.config(cfg)  # validate the scenario's overrides before starting anything
    security = LinkSecurity.from_config(run_cfg)  # and the link's security files: hil run
    if security.on:  # starts the gateway (listening) and is a client of it
        security.tls_settings(listen=True)
        security.tls_settings(listen=False)
    inputs.tell(origins)
    holder: list[Any] = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda number, _: holder and holder[0].stop(
            f"interrupted by {signal.Signals(number).name}"))
    with Progress(transient=False) as bar:
        task = bar.add_task(f"{scen.name} (hil, {scen.duration_s:.0f} s)", total=1.0)
        body, folder = run_hil(scen, cfg, str(config.locate(args.config)), args.overrides,
                               Path(args.runs),
                               lambda f: bar.update(task, completed=f), holder.append)
        if not body.get("cut_short"):
            bar.update(task, completed=1.0)
    print_run_summary(body, folder)
    if body.get("cut_short"):
        print(f"hil run: incomplete ({body.get('reason', 'cut short')}); what was recorded is "
              f"in {folder}", file=sys.stderr)
        return INCOMPLETE
    return 0 if body["passed"] else 1
