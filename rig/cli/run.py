"""``hil run [SCENARIO]``: a HIL run over the real bus and link, writing a run folder."""

from __future__ import annotations

import argparse
import signal
from pathlib import Path
from typing import Any

from protocol.endpoints import address_of
from protocol.errors import InputError
from protocol.security import LinkSecurity
from rig import config
from rig.cli import inputs, summary
from rig.records.buslog import BUS_LOG, check_format

ENDPOINT_PROTOCOLS = ("tcp", "tls", "quic", "udp")


def register(subparsers: Any, common: argparse.ArgumentParser) -> None:
    p = subparsers.add_parser("run", parents=[common],
                              help="HIL run of a scenario over the bus and the Zenoh link")
    p.add_argument("scenario", nargs="?", default="paper-nominal",
                   help="scenario name (scenarios/NAME.toml) or file (default paper-nominal)")
    p.add_argument("--runs", default="runs", metavar="DIR", help="where run folders go")
    p.add_argument("--no-expectations", action="store_true",
                   help="run a scenario without expectations (it passes when it completes)")
    p.add_argument("--rig", default=None, metavar="ENDPOINT",
                   help="play against a rig that `hil rig` serves at ENDPOINT (e.g. "
                        "tls/10.0.0.1:7447): only the controller and the console start here; "
                        "the rig's records are fetched and evaluated on rig time")
    add_ci_options(p)
    p.add_argument("--bus-log", default=BUS_LOG, metavar="NAME",
                   help="the rig bus log; its suffix chooses the format: .log (candump, "
                        "default bus.log), .blf, .asc, .trc, .mf4 (needs asammdf); a bare name "
                        "goes in the run folder")
    p.set_defaults(func=run)


def add_ci_options(p: argparse.ArgumentParser) -> None:
    """``--junit FILE`` and ``--json``, shared by ``hil run`` and ``hil sim``."""
    p.add_argument("--junit", default=None, metavar="FILE",
                   help="write the expectations as JUnit XML for CI (also when a run fails)")
    p.add_argument("--json", action="store_true",
                   help="print the summary as one JSON document on stdout (the rest on stderr)")


def check_rig(args: argparse.Namespace) -> None:
    """``--rig ENDPOINT`` names a Zenoh endpoint with a host and a port; the bus log is the
    rig's (candump)."""
    proto, host, port = address_of(args.rig)
    if proto not in ENDPOINT_PROTOCOLS or not host or port is None or not 0 < port < 65536:
        raise InputError(f"--rig {args.rig!r}: must be an endpoint PROTOCOL/HOST:PORT with "
                         f"PROTOCOL one of {', '.join(ENDPOINT_PROTOCOLS)} and PORT in 1..65535 "
                         "(the rig's link.endpoint), e.g. tls/10.0.0.1:7447")
    if Path(args.bus_log).suffix != Path(BUS_LOG).suffix:
        raise InputError(f"--bus-log {args.bus_log}: with --rig the bus log is the rig's, "
                         f"fetched as candump ({BUS_LOG})")


def run(args: argparse.Namespace) -> int:
    from rich.progress import Progress

    from rig.runs.pipeline import run_hil

    summary.check_junit(args.junit)
    check_format(args.bus_log, "--bus-log")
    if args.rig is not None:
        check_rig(args)
        args.overrides = [*args.overrides, f"link.endpoint={args.rig}"]
    cfg, scen, origins = inputs.load(args, "hil")
    run_cfg = scen.config(cfg)  # validate the scenario's overrides before starting anything
    security = LinkSecurity.from_config(run_cfg)  # and the link's security files: hil run
    if security.on:  # starts the gateway (listening, one host) and is a client of it
        if args.rig is None:
            security.tls_settings(listen=True)
        security.tls_settings(listen=False)
    inputs.tell(origins)
    holder: list[Any] = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda number, _: holder and holder[0].stop(
            f"interrupted by {signal.Signals(number).name}"))
    with summary.stdout_for_json(args.json):
        with Progress(transient=False) as bar:
            task = bar.add_task(f"{scen.name} (hil, {scen.duration_s:.0f} s)", total=1.0)
            body, folder = run_hil(scen, cfg, str(config.locate(args.config)), args.overrides,
                                   Path(args.runs),
                                   lambda f: bar.update(task, completed=f), holder.append,
                                   bus_log=args.bus_log, remote=args.rig is not None)
            if not body.get("cut_short"):
                bar.update(task, completed=1.0)
        summary.print_run_summary(body, folder)
    return summary.finish("run", body, folder, args.junit, args.json)
