"""The processes of a HIL run (``hil run``, DESIGN §5), each separate: the gateway (which records
the rig bus to ``bus.log``), the emulator (with its Zenoh fault listener), the controller
(console site, through the ``zenoh`` interface) and the scripted console. The orchestrator
restarts the controller on a ``controller_restart`` event and stops everything at the end (also
on Ctrl-C); what the processes recorded stays in the run folder (rig.runs.pipeline evaluates it).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from protocol.link import LinkKeys
from protocol.sessions import client_session, wait_alive
from rig.scenario import Scenario

START_TIMEOUT_S = 30.0
BACKGROUND_NICE = 10  # the scripted console yields the CPU to the loop
STOP_TIMEOUT_S = 15.0


@dataclass
class Child:
    name: str
    popen: subprocess.Popen
    started_wall: float


@dataclass
class RunState:
    """What the orchestrator did: processes, restarts, whether the run was cut short."""

    children: list[Child] = field(default_factory=list)
    controller_files: list[tuple[Path, Path]] = field(default_factory=list)
    restarts: list[dict[str, Any]] = field(default_factory=list)
    t0_wall: float | None = None
    cut_short: bool = False

    def as_json(self) -> dict[str, Any]:
        """The ``run.json`` of the run folder."""
        return {"t0_wall_s": self.t0_wall, "cut_short": self.cut_short,
                "restarts": self.restarts,
                "exit_codes": {f"{c.name}-{i}": c.popen.returncode
                               for i, c in enumerate(self.children)}}


class Orchestrator:
    """Runs one scenario; ``run()`` returns the RunState once every process has stopped."""

    def __init__(self, cfg: dict[str, Any], scenario: Scenario, folder: Path, config_path: str,
                 overrides: list[str], progress: Any = None) -> None:
        self.cfg, self.scenario, self.folder = cfg, scenario, folder
        self.base_args = ["--config", config_path]
        for item in [*scenario.override_items(), *overrides]:
            self.base_args += ["--set", item]
        self.progress = progress
        self.state = RunState()
        self._stop = threading.Event()
        self.keys = LinkKeys.from_channel(f"hil/{cfg['rig']['name']}")
        (folder / "logs").mkdir(exist_ok=True)

    def stop(self) -> None:
        self.state.cut_short = True
        self._stop.set()

    def run(self) -> RunState:
        self._start_rig()
        session = None
        try:
            session = client_session(self.cfg, "hil run", START_TIMEOUT_S)
            if self._ready(session):
                self._play(session)
        finally:
            self._stop_all()
            if session is not None:
                session.close()
        return self.state

    def _spawn(self, name: str, *extra: str) -> Child:
        cmd = [sys.executable, "-m", "rig.cli.main", name, *self.base_args, *extra]
        log = open(self.folder / "logs" / f"{name}.log", "a")  # noqa: SIM115 - child owns it
        child = Child(name, subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT),
                      time.time())
        if name == "console":  # not preexec_fn: this process has threads (Zenoh) by now
            try:
                os.setpriority(os.PRIO_PROCESS, child.popen.pid, BACKGROUND_NICE)
            except OSError:
                pass  # it already ended: nothing to yield
        self.state.children.append(child)
        return child

    def _start_rig(self) -> None:
        f = self.folder
        self._spawn("gateway", "--quiet", "--summary", str(f / "gateway.json"),
                    "--bus-log", str(f / "bus.log"))
        self._spawn("emulator", "--quiet", "--zenoh", "--trace", str(f / "truth.csv"),
                    "--summary", str(f / "emulator.json"))

    def _start_controller(self) -> None:
        n = len(self.state.controller_files) + 1
        trace, summary = self.folder / f"controller-{n}.csv", self.folder / f"controller-{n}.json"
        self.state.controller_files.append((trace, summary))
        self._spawn("controller", "--quiet", "--trace", str(trace), "--summary", str(summary))

    def _ready(self, session: Any) -> bool:
        for name in ("gateway", "emulator"):
            if not wait_alive(session, self.keys.alive(name), START_TIMEOUT_S):
                print(f"error: hil run: the {name} did not come up (see {self.folder}/logs)",
                      file=sys.stderr)
                self.state.cut_short = True
                return False
        self._start_controller()
        if not wait_alive(session, self.keys.alive("controller"), START_TIMEOUT_S):
            print(f"error: hil run: the controller did not come up (see {self.folder}/logs)",
                  file=sys.stderr)
            self.state.cut_short = True
            return False
        return True

    def _play(self, session: Any) -> None:
        console = self._spawn("console", "--script", self.scenario.name, "--log",
                              str(self.folder / "console.json"))
        if not wait_alive(session, self.keys.alive("console"), START_TIMEOUT_S):
            self.state.cut_short = True
            return
        t0 = time.time()
        self.state.t0_wall = t0
        restarts = sorted((e for e in self.scenario.events if e.kind == "controller_restart"),
                          key=lambda e: e.at_s)
        while console.popen.poll() is None and not self._stop.wait(0.05):
            t = time.time() - t0
            if restarts and restarts[0].at_s <= t:
                self._restart_controller(restarts.pop(0).value, t)
            if self.progress:
                self.progress(min(1.0, t / self.scenario.duration_s))

    def _restart_controller(self, down_s: float, at_s: float) -> None:
        child = next(c for c in reversed(self.state.children) if c.name == "controller")
        child.popen.send_signal(signal.SIGKILL)
        child.popen.wait(STOP_TIMEOUT_S)
        self.state.restarts.append({"at_s": at_s, "kind": "controller_restart", "value": down_s})
        self._stop.wait(down_s)
        self._start_controller()

    def _stop_all(self) -> None:
        order = {"console": 0, "controller": 1, "emulator": 2, "gateway": 3}
        for child in sorted(self.state.children, key=lambda c: order[c.name]):
            if child.popen.poll() is None:
                child.popen.send_signal(signal.SIGTERM)
                try:
                    child.popen.wait(STOP_TIMEOUT_S)
                except subprocess.TimeoutExpired:
                    child.popen.kill()
                    child.popen.wait()
