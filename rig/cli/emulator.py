"""``hil emulator``: run the emulated drive, encoder and gauge amplifier on the configured bus."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Any

from emulator.node import OWN_IDS, EmulatorNode
from emulator.truth import TruthRow
from protocol.bus import open_bus
from protocol.errors import InputError
from rig import config
from rig.cli.summary import format_emulator_line, print_emulator_summary
from rig.process import stop_on_signals, tune_for_realtime
from rig.records.tickcsv import TickCsvWriter


def register(subparsers: Any, common: argparse.ArgumentParser) -> None:
    p = subparsers.add_parser("emulator", parents=[common], help="run the rig emulator on the bus")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="stop after S seconds (default: run until Ctrl-C)")
    p.add_argument("--trace", default=None, metavar="FILE", help="ground-truth CSV, one row a tick")
    p.add_argument("--summary", default=None, metavar="FILE",
                   help="write the final counters and timing as JSON")
    p.add_argument("--quiet", action="store_true", help="no live summary")
    p.add_argument("--zenoh", action="store_true",
                   help="take plant/sensor faults from Zenoh (hil fault) via link.endpoint")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    cfg = config.load(args.config, args.overrides)
    if args.duration is not None and not args.duration > 0:
        raise InputError(f"--duration = {args.duration}: must be > 0")
    tuned = tune_for_realtime(cfg["timing"]["realtime_priority"])
    bus = open_bus(cfg["bus"], own_ids=OWN_IDS)
    live = None if args.quiet else (lambda snap: print(format_emulator_line(snap), flush=True))
    truth = TickCsvWriter(args.trace, TruthRow._fields) if args.trace else None
    node = EmulatorNode(cfg, bus, truth.write if truth else None, on_second=live)
    faults = None
    if args.zenoh:
        from emulator.fault_listener import FaultListener
        from protocol.endpoints import split_endpoints
        from protocol.security import LinkSecurity

        faults = FaultListener(node, cfg["rig"]["name"], split_endpoints(cfg["link"]["endpoint"]),
                               security=LinkSecurity.from_config(cfg, role="rig")).start()
    stop_on_signals(node.stop)
    if not args.quiet:
        bus_cfg = cfg["bus"]
        print(f"emulator on {bus_cfg['interface']} {bus_cfg['channel']}:{bus_cfg['port']} "
              f"({', '.join(tuned) or 'default scheduling'}); Ctrl-C stops", flush=True)
    closed = True
    try:
        node.run(args.duration)
    finally:
        if faults:
            closed = faults.close()
        if truth:
            truth.close()
        bus.shutdown()
        snapshot = node.snapshot()
        if args.summary:
            Path(args.summary).write_text(json.dumps(snapshot, indent=1))
    if not args.quiet:
        print_emulator_summary(snapshot)
    if not closed:
        print("emulator: its Zenoh session did not close in time; leaving without it",
              file=sys.stderr, flush=True)
        sys.stdout.flush()
        os._exit(0)
    return 0
