"""``hil gateway``: the rig end of the operator link, between the rig bus and Zenoh."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from protocol.bus import open_bus
from protocol.endpoints import split_endpoints
from protocol.errors import InputError
from protocol.security import LinkSecurity
from protocol.sessions import open_session
from rig import config
from rig.link.gateway import Gateway, timing_stats_us
from rig.process import log_line, stop_on_signals, tune_for_realtime
from rig.security.refusals import RefusalLog


def register(subparsers: Any, common: argparse.ArgumentParser) -> None:
    p = subparsers.add_parser("gateway", parents=[common],
                              help="rig end of the Zenoh link: rig bus <-> Zenoh with link delays")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="stop after S seconds (default: run until Ctrl-C)")
    p.add_argument("--bus-log", default=None, metavar="FILE",
                   help="record every rig-bus frame to a python-can log (.log candump, .asc, ...)")
    p.add_argument("--summary", default=None, metavar="FILE",
                   help="write the final counters and timing as JSON")
    p.add_argument("--quiet", action="store_true", help="no live line (faults are still logged)")
    p.set_defaults(func=run)


class LiveLine:
    """Prints one line a second with the figures of that second."""

    def __init__(self) -> None:
        self._seen = {"forward": 0, "return": 0}

    def __call__(self, gw: Gateway) -> None:
        p99 = {}
        for direction, samples in gw.release_error_s.items():
            new = samples.since(self._seen[direction])
            self._seen[direction] = samples.total
            p99[direction] = timing_stats_us(new)["p99_us"]
        c = gw.counts
        print(f"t={gw.uptime_s:7.2f}s  down {c['down_frames']} -> rig "
              f"{c['forwarded']}  rig {c['rig_frames']} -> up {c['returned']}  release p99 "
              f"{p99['forward']:.0f}/{p99['return']:.0f} us  delay {gw.forward.delay:g}/"
              f"{gw.back.delay:g} s  dropped {gw.forward.dropped}/{gw.back.dropped}", flush=True)


def run(args: argparse.Namespace) -> int:
    cfg = config.load(args.config, args.overrides)
    if args.duration is not None and not args.duration > 0:
        raise InputError(f"--duration = {args.duration}: must be > 0")
    security = LinkSecurity.from_config(cfg)
    refusals = RefusalLog(security, log_line).start() if security.on else None
    snapshot: dict[str, Any] = {}
    try:
        serve(cfg, args, security, refusals, snapshot)
    finally:
        if refusals:
            refusals.close()
        if snapshot and refusals:
            snapshot["security"] = {"mode": security.mode, **refusals.counts}
        if args.summary and snapshot:
            Path(args.summary).write_text(json.dumps(snapshot, indent=1))
    if not args.quiet:
        print_summary(snapshot)
    return 0


def serve(cfg: dict[str, Any], args: argparse.Namespace, security: LinkSecurity,
          refusals: RefusalLog | None, snapshot: dict[str, Any]) -> None:
    """Open the session and the rig bus and run the gateway until it is stopped; its final
    figures go into ``snapshot`` (also when it fails)."""
    endpoints = security.endpoints(split_endpoints(cfg["link"]["endpoint"]))
    session = open_session(endpoints, listen=True, security=security, who="gateway")
    if refusals:
        refusals.watch(session)
    bus = gateway = None
    try:
        bus = open_bus(cfg["bus"])
        gateway = Gateway(cfg, bus, session, log=log_line,
                          on_second=None if args.quiet else LiveLine(), bus_log=args.bus_log)
        gateway.declare()
        tuned = tune_for_realtime(cfg["gateway"]["realtime_priority"])
        stop_on_signals(gateway.stop)
        link, bus_cfg = cfg["link"], cfg["bus"]
        log_line(f"gateway hil/{cfg['rig']['name']} on {','.join(endpoints)} <-> "
                 f"{bus_cfg['interface']} {bus_cfg['channel']}:{bus_cfg['port']}; forward "
                 f"{link['forward_delay_s']:g} s, return {link['return_delay_s']:g} s "
                 f"({', '.join(tuned) or 'default scheduling'})")
        log_line(f"gateway: {security.describe(listen=True)}")
        for endpoint in security.exposed(endpoints):
            log_line(f"gateway: WARNING: security is off on {endpoint}, which is not loopback: "
                     "anyone who reaches it can command the rig; set [link.security] mode = "
                     '"mtls" (hil keys makes the certificates)')
        gateway.run(args.duration)
    finally:
        session.close()
        if bus is not None:
            bus.shutdown()
        if gateway is not None:
            snapshot.update(gateway.snapshot())


def print_summary(snap: dict[str, Any]) -> None:
    """Final table of a gateway run."""
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"gateway: {snap['t_s']:.2f} s")
    table.add_column("figure")
    table.add_column("value", justify="right")
    for name, count in sorted(snap["counts"].items()):
        table.add_row(name, str(count))
    table.add_row("dropped forward / return", f"{snap['dropped']['forward']} / "
                                              f"{snap['dropped']['return']}")
    for direction, st in snap["release_error"].items():
        table.add_row(f"release error {direction} p50 / p99 / max",
                      f"{st['p50_us']:.0f} / {st['p99_us']:.0f} / {st['max_us']:.0f} us")
    lat = snap["down_latency"]
    table.add_row("can/down one-way latency p50 / p99 / max",
                  f"{lat['p50_us']:.0f} / {lat['p99_us']:.0f} / {lat['max_us']:.0f} us")
    seq = snap["down_sequence"]
    table.add_row("can/down gaps / reordered / late", f"{seq['gaps']} / {seq['reordered']} / "
                                                      f"{seq['late']}")
    Console().print(table)
