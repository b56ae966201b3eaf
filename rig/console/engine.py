"""The operator console's engine (DESIGN §1): tip reference out on ``ref``, faults out on
``fault/**``, telemetry and liveliness in. The scripted console plays a scenario's reference
profile and timed events; the interactive one (rig.console.tui) drives the same engine by keys.
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from protocol.faults import EVENTS
from protocol.link import FaultCommand, LinkKeys
from protocol.operator import decode_telemetry, encode_ref
from rig.console.faults import FaultTimeout, describe, send_fault
from rig.scenario import Scenario

REF_PERIOD_S = 0.005


@dataclass
class ConsoleState:
    """What the console knows: telemetry, processes alive, fault log."""

    telemetry: dict[str, Any] = field(default_factory=dict)
    alive: dict[str, bool] = field(default_factory=dict)
    log: list[dict[str, Any]] = field(default_factory=list)
    r_rad: float = 0.0

    def note(self, kind: str, **info: Any) -> None:
        self.log.append({"wall_s": time.time(), "kind": kind, **info})


class Console:
    """Connects the console to the rig's Zenoh keys (``session`` is an open Zenoh session)."""

    def __init__(self, session: Any, keys: LinkKeys, ack_timeout_s: float) -> None:
        self.session, self.keys, self.ack_timeout_s = session, keys, ack_timeout_s
        self.state = ConsoleState()
        self._ref = session.declare_publisher(keys.ref)
        self._subs = [session.declare_subscriber(keys.telemetry(), self._on_telemetry),
                      session.liveliness().declare_subscriber(keys.alive("**"), self._on_alive,
                                                              history=True)]

    def set_reference(self, r_rad: float) -> None:
        self.state.r_rad = r_rad
        self._ref.put(encode_ref(r_rad))

    def fault(self, kind: str, value: float, frame_id: int | None = None) -> None:
        """Send a fault in a thread; the ack (or its absence) lands in the log."""
        def send() -> None:
            cmd = FaultCommand(kind, value, frame_id)
            sent = time.time()
            try:
                ack = send_fault(self.session, self.keys, cmd, self.ack_timeout_s)
                self.state.note("fault", fault=kind, value=value, sent_wall_s=sent,
                                effective_wall_s=ack.t_effective, rig_t_s=ack.rig_t_s,
                                by=ack.by, error=ack.error, text=describe(ack))
            except FaultTimeout as err:
                self.state.note("fault", fault=kind, value=value, sent_wall_s=sent,
                                error=str(err))
        threading.Thread(target=send, daemon=True).start()

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()
        self._ref.undeclare()

    def _on_telemetry(self, sample: Any) -> None:
        try:
            values = decode_telemetry(bytes(sample.payload.to_bytes()))
        except ValueError:
            return
        source = str(sample.key_expr).rsplit("/", 1)[-1]
        self.state.telemetry[source] = values

    def _on_alive(self, sample: Any) -> None:
        name = str(sample.key_expr).rsplit("/", 1)[-1]
        up = str(sample.kind).endswith("PUT")
        if self.state.alive.get(name) != up:
            self.state.note("alive" if up else "gone", process=name)
        self.state.alive[name] = up


def play(console: Console, scenario: Scenario, stop: Callable[[], bool] = lambda: False,
         on_event: Callable[[dict], None] | None = None) -> float:
    """Play ``scenario``'s reference and events in real time; returns the wall time of t = 0."""
    events = sorted((e for e in scenario.events if EVENTS[e.kind].command), key=lambda e: e.at_s)
    t0 = time.time()
    console.state.note("start", scenario=scenario.name, t0_wall_s=t0)
    n = 0
    while not stop():
        t = time.time() - t0
        if t >= scenario.duration_s:
            break
        while events and events[0].at_s <= t:
            ev = events.pop(0)
            console.fault(EVENTS[ev.kind].name, ev.value, ev.frame_id)
            console.state.note("event", event=ev.kind, value=ev.value, at_s=ev.at_s)
            if on_event:
                on_event({"at_s": ev.at_s, "kind": ev.kind, "value": ev.value})
        console.set_reference(scenario.reference(t))
        n += 1
        time.sleep(max(0.0, t0 + n * REF_PERIOD_S - time.time()))
    console.state.note("end", t_wall_s=time.time())
    return t0


def write_log(path: Path, state: ConsoleState) -> None:
    path.write_text(json.dumps({"log": state.log, "telemetry": state.telemetry,
                                "alive": state.alive}, indent=1, default=str))
