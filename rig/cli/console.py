"""``hil console``: the operator console, interactive in a terminal or scripted by a scenario."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from protocol.link import LinkKeys
from protocol.sessions import client_session, wait_alive
from rig import config, scenario
from rig.console.engine import Console, play, write_log
from rig.process import stop_on_signals

AFTER_POLL_S = 0.5


def register(subparsers: Any, common: argparse.ArgumentParser) -> None:
    p = subparsers.add_parser("console", parents=[common], help="the operator console")
    p.add_argument("--script", default=None, metavar="SCENARIO",
                   help="play a scenario's reference and events (no terminal needed)")
    p.add_argument("--log", default=None, metavar="FILE", help="write the console log (JSON)")
    p.add_argument("--after", default=None, metavar="PROCESS",
                   help="start only once hil/<rig>/alive/PROCESS is there (e.g. controller)")
    p.add_argument("--capture", default=None, metavar="FILE",
                   help="interactive: write the last screen as text at exit")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    cfg = config.load(args.config, args.overrides)
    scen = scenario.load(args.script) if args.script else None
    keys = LinkKeys.from_channel(f"hil/{cfg['rig']['name']}")
    session = client_session(cfg, "console")
    stopping = [False]
    stop_on_signals(lambda: stopping.__setitem__(0, True))
    if args.after:  # started beside that process (hil run): ready, but not before it is
        while not (stopping[0] or wait_alive(session, keys.alive(args.after), AFTER_POLL_S)):
            pass
    token = session.liveliness().declare_token(keys.alive("console"))
    console = Console(session, keys, cfg["link"]["ack_timeout_s"])
    try:
        if scen is not None:
            play(console, scen, stop=lambda: stopping[0])
        else:
            from rig.console.tui import run_tui

            run_tui(console, cfg, stop=lambda: stopping[0], capture=args.capture)
    finally:
        if args.log:
            write_log(Path(args.log), console.state)
        console.close()
        token.undeclare()
        session.close()
    return 0
