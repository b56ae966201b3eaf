"""``hil fault KIND VALUE``: inject a fault at run time and print its acknowledgement.

Kinds: delay S, return-delay S, link-cut S, jitter S, loss P (gateway); payload KG,
gauge-offset NM, gauge-drift NM/s, gauge-noise NM (emulator); corrupt FRAME_ID COUNT (whoever
sends or carries that frame). Exit codes: 0 acknowledged, 1 no ack or rejected, 2 bad value.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from protocol.link import FAULT_KINDS, LinkKeys, session_config, split_endpoints
from protocol.security import LinkSecurity
from rig import config
from rig.console.faults import FaultTimeout, FaultValueError, describe, parse_fault, send_fault


def register(subparsers: Any, common: argparse.ArgumentParser) -> None:
    p = subparsers.add_parser("fault", parents=[common], help="inject a fault at run time",
                              description=__doc__.split("\n\n", 1)[1],
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("kind", choices=FAULT_KINDS, metavar="KIND", help=", ".join(FAULT_KINDS))
    p.add_argument("values", nargs="+", metavar="VALUE",
                   help="the value (corrupt: frame id and count)")
    p.add_argument("--timeout", type=float, default=None, metavar="S",
                   help="wait this long for the ack (default link.ack_timeout_s)")
    p.add_argument("--json", action="store_true", help="print the ack as one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import zenoh

    cfg = config.load(args.config, args.overrides)
    try:
        cmd = parse_fault(args.kind, args.values)
    except FaultValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    timeout_s = cfg["link"]["ack_timeout_s"] if args.timeout is None else args.timeout
    if timeout_s <= 0:
        print(f"error: --timeout = {timeout_s:g}: must be > 0", file=sys.stderr)
        return 2
    endpoints = split_endpoints(cfg["link"]["endpoint"])
    security = LinkSecurity.from_config(cfg)
    try:
        session = zenoh.open(session_config(endpoints, listen=False,
                                            connect_timeout_s=cfg["link"]["connect_timeout_s"],
                                            security=security))
    except zenoh.ZError as err:
        print(f"error: fault {cmd.kind}: no rig gateway reachable at {','.join(endpoints)} "
              f"within {cfg['link']['connect_timeout_s']:g} s ({str(err).split(' at /')[0]})",
              file=sys.stderr)
        return 1
    try:
        ack = send_fault(session, LinkKeys(cfg["rig"]["name"]), cmd, timeout_s)
    except FaultTimeout as err:
        acl = (f"; security {security.mode}: only the identity '{security.console_identity}' "
               "may send faults" if security.on else "")
        print(f"error: {err}{acl}", file=sys.stderr)
        return 1
    finally:
        session.close()
    if ack.error:
        print(f"error: fault {ack.kind}: rejected by the {ack.by}: {ack.error}", file=sys.stderr)
        return 1
    print(ack.as_json() if args.json else describe(ack), flush=True)
    return 0
