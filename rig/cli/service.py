"""``hil rig``: the rig site (gateway + emulator) as a service for console hosts' remote runs."""

from __future__ import annotations

import argparse
import signal
from pathlib import Path
from typing import Any

from protocol.security import LinkSecurity
from rig import config, scenario
from rig.cli.inputs import tell

STOPPED_BY_FAILURE = 1
"""Exit status when a rig process died or stopped answering (0: stopped by Ctrl-C/SIGTERM)."""


def register(subparsers: Any, common: argparse.ArgumentParser) -> None:
    p = subparsers.add_parser("rig", parents=[common],
                              help="the rig site as a service: gateway + emulator, records "
                                   "served over Zenoh for `hil run --rig` from a console host")
    p.add_argument("--records", default="rig-records", metavar="DIR",
                   help="where the service's records folder goes (default rig-records)")
    p.add_argument("--scenario", default=None, metavar="NAME",
                   help="run the rig with this scenario's [config] (its payload, delays, gauge "
                        "...), as `hil run --rig` of that scenario needs")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from rig.runs import folder as run_folder
    from rig.runs.service import RigService

    path = config.locate(args.config)
    cfg = config.load(path, args.overrides)
    scen = scenario.load(args.scenario).with_sets(args.overrides) if args.scenario else None
    rig_cfg = scen.config(cfg) if scen else cfg
    security = LinkSecurity.from_config(rig_cfg, role="rig")  # the files, before any start
    if security.on:
        security.tls_settings(listen=True)
        security.tls_settings(listen=False)
    folder = run_folder.new_folder(f"rig-{cfg['rig']['name']}", "hil", Path(args.records),
                                   "--records")
    tell(f"config {config.origin(path)}"
         + (f"; scenario {config.origin(scen.path)} ([config] only)" if scen else ""))
    service = RigService(rig_cfg, folder, str(path), args.overrides, scen, tell=tell)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda number, _: service.stop(
            f"stopped by {signal.Signals(number).name}"))
    state = service.run()
    stopped = (state.reason or "").startswith("stopped by ")
    tell(f"hil rig: {state.reason or 'stopped'}; the records are in {folder}")
    return 0 if stopped else STOPPED_BY_FAILURE
