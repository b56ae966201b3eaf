"""``hil controller``: the controller process as a CAN node (DESIGN §1).

At the console site (default) it reaches the rig's bus through the ``zenoh`` python-can interface,
so the link delay is in its loop; at the rig site it uses the local bus. It takes the operator's
tip reference from ``hil/<rig>/ref`` and publishes ``telemetry/controller``.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
from pathlib import Path
from typing import Any

import can

from protocol.bus import open_bus
from protocol.errors import LinkError
from protocol.link import LinkKeys
from protocol.operator import decode_ref, encode_telemetry
from protocol.sessions import client_session
from rig import config
from rig.process import stop_on_signals, tune_for_realtime
from rig.records.tickcsv import TickCsvWriter
from rig.zenoh_bus import open_link_bus

EVENT_COLUMNS = ("core_tick", "event")  # the --events CSV (controller.node's record_event)
FIT_WORKER_START_S = 15.0  # the controller waits this long for its fit worker before going alive
# (hil run waits 30 s for it in all, process start and Zenoh session included)


def register(subparsers: Any, common: argparse.ArgumentParser) -> None:
    p = subparsers.add_parser("controller", parents=[common], help="run the controller process")
    p.add_argument("--site", choices=["console", "rig"], default="console",
                   help="console: through the Zenoh link (default); rig: on the local bus")
    p.add_argument("--duration", type=float, default=None, metavar="S")
    p.add_argument("--trace", default=None, metavar="FILE", help="per-step CSV")
    p.add_argument("--summary", default=None, metavar="FILE", help="final counters as JSON")
    p.add_argument("--events", default=None, metavar="FILE",
                   help="CSV of the events between steps (fits, reference take-over) for replay")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=run)


class Reference:
    """The latest operator tip reference [rad] (written by the Zenoh thread); None before the
    first one (the controller then holds the arm where it is)."""

    def __init__(self) -> None:
        self.r_rad: float | None = None
        self.updates = self.rejected = 0
        self._lock = threading.Lock()

    def on_sample(self, sample: Any) -> None:
        try:
            value = decode_ref(bytes(sample.payload.to_bytes()))
        except ValueError:
            self.rejected += 1
            return
        with self._lock:
            self.r_rad = value
            self.updates += 1

    def __call__(self) -> float | None:
        return self.r_rad


def open_controller_bus(cfg: dict[str, Any], site: str) -> can.BusABC:
    """The rig's bus: the local one at the rig site (its own frames dropped unread when they
    loop back), through the Zenoh link at the console's."""
    if site != "rig":
        return open_link_bus(cfg)
    from controller.node import OWN_IDS

    return open_bus(cfg["bus"], own_ids=OWN_IDS)


def _early_fit_worker(cfg: dict[str, Any]) -> Any:
    """flexhil's own controller's fit worker process, started before this process's imports
    and set-up (~1 s), so that its own start (~0.5 s of CPU, niced) does not come after them."""
    if cfg["controller"]["kind"] != "builtin" or cfg["estimator"]["fit_runner"] != "process":
        return None
    from controller.fitting import start_worker

    return start_worker()


def run(args: argparse.Namespace) -> int:
    cfg = config.load(args.config, args.overrides)
    worker = _early_fit_worker(cfg)
    from controller.core import ControllerCore  # here: every hil process imports this module
    from controller.node import ControllerNode, StepRow
    from rig.under_test import build_core

    core = build_core(cfg)  # a controller that does not load is told before the bus is opened
    keys = LinkKeys.from_channel(f"hil/{cfg['rig']['name']}")
    bus = open_controller_bus(cfg, args.site)
    try:
        session = client_session(cfg, "controller", cfg["link"]["connect_timeout_s"],
                                 role="controller")
    except LinkError:
        bus.shutdown()
        raise
    reference = Reference()
    subscriber = session.declare_subscriber(keys.ref, reference.on_sample)
    publisher = session.declare_publisher(keys.telemetry("controller"))
    tuned = tune_for_realtime(cfg["controller"]["realtime_priority"], all_threads=True)
    steps = TickCsvWriter(args.trace, StepRow._fields) if args.trace else None
    # a few rows a second, each flushed: a killed controller leaves them all
    events = TickCsvWriter(args.events, EVENT_COLUMNS, flush_every=1) if args.events else None
    if not isinstance(core, ControllerCore):  # a user's controller: no delay fits to run
        cfg = {**cfg, "estimator": {**cfg["estimator"], "fit_runner": "inline"}}
    node = ControllerNode(cfg, bus, core, reference,
                          lambda values: publisher.put(encode_telemetry(values)),
                          steps.write if steps else None,
                          (lambda tick, event: events.write((tick, event))) if events else None,
                          worker)
    token: list[Any] = []

    def ready(worker_up: bool) -> None:
        """Alive once the fit worker is up (hil run then starts the scenario), so that its
        start does not take the CPU from the first moves; the drive is served meanwhile."""
        if not worker_up:
            print("controller: the fit worker is not up yet; going on", file=sys.stderr)
        token.append(session.liveliness().declare_token(keys.alive("controller")))
        if not args.quiet:
            print(f"controller ({args.site} site) on {bus.channel_info} "
                  f"({', '.join(tuned) or 'default scheduling'}); Ctrl-C stops", flush=True)

    stop_on_signals(node.stop)
    try:
        node.run(args.duration, ready, FIT_WORKER_START_S)
    finally:
        snapshot = {**node.snapshot(), "reference_updates": reference.updates}
        if args.summary:
            Path(args.summary).write_text(json.dumps(snapshot, indent=1, default=str))
        for entity in (subscriber, *token, publisher):
            entity.undeclare()
        session.close()
        bus.shutdown()
        for writer in (steps, events):
            if writer:
                writer.close()
    if not args.quiet:
        print(json.dumps({k: snapshot[k] for k in ("steps", "stale_sends", "lost_frames")}))
    return 0
