"""``hil fault KIND VALUE``: inject a fault at run time and print its acknowledgement.

Kinds: delay S, return-delay S, link-cut S, jitter S, loss P (gateway); payload KG,
gauge-offset NM, gauge-drift NM/s, gauge-noise NM (emulator); corrupt FRAME_ID COUNT (whoever
sends or carries that frame). Exit codes: 0 acknowledged, 1 no ack or rejected, 2 bad value.
"""

from __future__ import annotations

import argparse
from typing import Any

from protocol.errors import InputError, LinkError
from protocol.faults import COMMANDS, parse_request
from protocol.link import FaultCommand, LinkKeys
from protocol.security import LinkSecurity
from protocol.sessions import client_session
from rig import config
from rig.console.faults import describe, send_fault


def register(subparsers: Any, common: argparse.ArgumentParser) -> None:
    p = subparsers.add_parser("fault", parents=[common], help="inject a fault at run time",
                              description=__doc__.split("\n\n", 1)[1],
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("kind", choices=COMMANDS, metavar="KIND", help=", ".join(COMMANDS))
    p.add_argument("values", nargs="+", metavar="VALUE",
                   help="the value (corrupt: frame id and count)")
    p.add_argument("--timeout", type=float, default=None, metavar="S",
                   help="wait this long for the ack (default link.ack_timeout_s)")
    p.add_argument("--json", action="store_true", help="print the ack as one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    cfg = config.load(args.config, args.overrides)
    value, frame_id = parse_request(args.kind, args.values)
    cmd = FaultCommand(args.kind, value, frame_id)
    timeout_s = cfg["link"]["ack_timeout_s"] if args.timeout is None else args.timeout
    if not timeout_s > 0:
        raise InputError(f"--timeout = {timeout_s:g}: must be > 0")
    security = LinkSecurity.from_config(cfg)
    note = (f"; security {security.mode}: only the identity '{security.console_identity}' may "
            f"send faults (this one: '{security.identity}')" if security.on else "")
    session = client_session(cfg, f"fault {cmd.kind}", cfg["link"]["connect_timeout_s"])
    try:
        ack = send_fault(session, LinkKeys(cfg["rig"]["name"]), cmd, timeout_s, note)
    finally:
        session.close()
    if ack.error:
        raise LinkError(f"fault {ack.kind}: rejected by the {ack.by}: {ack.error}")
    print(ack.as_json() if args.json else describe(ack), flush=True)
    return 0
