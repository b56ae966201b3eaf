"""``hil console``: the operator console, interactive in a terminal or scripted by a scenario."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from protocol.link import LinkKeys
from protocol.sessions import client_session, wait_alive
from rig import config, scenario
from rig.console.engine import Console, play, write_log
from rig.process import stop_on_signals

AFTER_POLL_S = 0.5
WAIT_NOTICE_S = 5.0  # how often a waiting console says what it waits for


def register(subparsers: Any, common: argparse.ArgumentParser) -> None:
    p = subparsers.add_parser("console", parents=[common], help="the operator console")
    p.add_argument("--script", default=None, metavar="SCENARIO",
                   help="play a scenario's reference and events (no terminal needed)")
    p.add_argument("--log", default=None, metavar="FILE", help="write the console log (JSON)")
    p.add_argument("--after", default=None, metavar="PROCESS[,...]",
                   help="start only once hil/<rig>/alive/PROCESS is there; default with "
                        "--script: controller (emulator when controller.kind = external); "
                        "'none': at once")
    p.add_argument("--capture", default=None, metavar="FILE",
                   help="interactive: write the last screen as text at exit")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    cfg = config.load(args.config, args.overrides)
    scen = scenario.load(args.script) if args.script else None
    keys = LinkKeys.from_channel(f"hil/{cfg['rig']['name']}")
    session = client_session(cfg, "console", cfg["link"]["connect_timeout_s"])
    stopping = [False]
    stop_on_signals(lambda: stopping.__setitem__(0, True))
    for name in _awaited(args.after, scen is not None, cfg):
        _wait_for(session, keys, name, stopping)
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


def _awaited(after: str | None, scripted: bool, cfg: dict[str, Any]) -> list[str]:
    """The processes to wait for: ``--after``'s, else a script's (the controller, or the
    emulator with an external controller: a scenario played to nobody is lost)."""
    if after is not None:
        return [] if after == "none" else [n.strip() for n in after.split(",") if n.strip()]
    if not scripted:
        return []
    return ["emulator" if cfg["controller"]["kind"] == "external" else "controller"]


def _wait_for(session: Any, keys: LinkKeys, name: str, stopping: list[bool]) -> None:
    """Poll hil/<rig>/alive/NAME, saying every WAIT_NOTICE_S what the console waits for."""
    start = notice = time.monotonic()
    while not (stopping[0] or wait_alive(session, keys.alive(name), AFTER_POLL_S)):
        if time.monotonic() - notice >= WAIT_NOTICE_S:
            notice = time.monotonic()
            print(f"console: waiting for the {name} ({keys.alive(name)}) for "
                  f"{notice - start:.0f} s; start it (hil {name}), or --after none",
                  file=sys.stderr, flush=True)
