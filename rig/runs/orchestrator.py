"""The processes of a HIL run (``hil run``, DESIGN §5), each separate: the gateway (which records
the rig bus to the run's bus log, ``bus.log`` by default), the emulator (with its Zenoh fault
listener), the controller (console site, through the ``zenoh`` interface) and the scripted
console.

The orchestrator supervises them: it waits for each to come up (its liveliness token), watches
every one it started (exit status and liveliness) and stops the run as soon as one dies or stops
answering, naming it, its exit status and the last lines of its log. It restarts the controller
on a ``controller_restart`` event and stops everything at the end, on Ctrl-C or SIGTERM. Every
child dies with it, even when it is killed (``HIL_PARENT_PID``: rig.process.die_with_parent);
what the children recorded stays in the run folder (rig.runs.pipeline evaluates it).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from protocol.bus import open_bus
from protocol.errors import LinkError
from protocol.frames import message
from protocol.link import LinkKeys
from protocol.sessions import client_session, wait_alive
from rig.process import PARENT_ENV
from rig.records.buslog import BUS_LOG
from rig.records.logs import LOGS
from rig.scenario import Scenario

START_TIMEOUT_S = 30.0
BACKGROUND_NICE = 10  # the scripted console, once alive, yields the CPU to the loop
STOP_TIMEOUT_S = 15.0
POLL_S = 0.05
LOG_TAIL_LINES = 8
HEARTBEAT_ID = message("HEARTBEAT_CONTROLLER").frame_id


def bus_log_path(folder: Path, name: str | None) -> Path:
    """Where a run's bus log goes: a bare name (the default BUS_LOG) in the run folder, a path
    with a folder where it says."""
    name = name or BUS_LOG
    return folder / name if Path(name).name == name else Path(name).resolve()


@dataclass
class Child:
    name: str
    popen: subprocess.Popen
    log: Path
    started_mono: float = field(default_factory=time.monotonic)
    retired: bool = False  # stopped on purpose (a controller restart): its end is no failure

    def tail(self, lines: int = LOG_TAIL_LINES) -> list[str]:
        """The last lines of its log."""
        try:
            return self.log.read_text(errors="replace").splitlines()[-lines:]
        except OSError:
            return []


@dataclass
class RunState:
    """What the orchestrator did: processes, restarts, whether and why the run was cut short."""

    children: list[Child] = field(default_factory=list)
    controller_files: list[tuple[Path, Path]] = field(default_factory=list)
    restarts: list[dict[str, Any]] = field(default_factory=list)
    bus_log: Path | None = None  # the gateway's record of the rig bus
    t0_wall: float | None = None
    t0_tick: float | None = None  # the rig tick at t0_wall, when the rig is another host's
    cut_short: bool = False
    reason: str | None = None

    def as_json(self) -> dict[str, Any]:
        """The ``run.json`` of the run folder."""
        return {"t0_wall_s": self.t0_wall, "t0_tick": self.t0_tick,
                "cut_short": self.cut_short, "reason": self.reason,
                "bus_log": None if self.bus_log is None else str(self.bus_log),
                "restarts": self.restarts,
                "exit_codes": {f"{c.name}-{i}": c.popen.returncode
                               for i, c in enumerate(self.children)}}


class Orchestrator:
    """Runs one scenario; ``run()`` returns the RunState once every process has stopped."""

    role = "console"  # the link identity of its own session (rig.runs.service: the rig's)
    plays = True  # starts flexhil's controller and the console (hil rig: a console host does)

    def __init__(self, cfg: dict[str, Any], scenario: Scenario | None, folder: Path,
                 config_path: str,
                 overrides: list[str], progress: Callable[[float], None] | None = None,
                 tell: Callable[[str], None] | None = None, bus_log: Path | None = None
                 ) -> None:
        """``progress`` gets the scenario's progress [0, 1]; ``tell`` each line about a process
        that failed (stderr by default); ``bus_log`` where the gateway records the rig bus
        (default ``folder/bus.log``)."""
        self.cfg, self.scenario, self.folder = cfg, scenario, folder
        self.who = "hil run"
        self.base_args = ["--config", config_path]
        for item in [*(scenario.override_items() if scenario else []), *overrides]:
            self.base_args += ["--set", item]
        self.progress = progress
        self.tell = tell or (lambda line: print(line, file=sys.stderr, flush=True))
        self.state = RunState(bus_log=bus_log or folder / BUS_LOG)
        self._stop = threading.Event()
        self.keys = LinkKeys.from_channel(f"hil/{cfg['rig']['name']}")
        self._seen: dict[str, tuple[float, float]] = {}  # name -> (last token put, last delete)
        self._console: Child | None = None  # started beside the controller, waiting for it
        (folder / LOGS).mkdir(exist_ok=True)

    def stop(self, reason: str = "interrupted") -> None:
        """Cut the run short (safe from a signal handler)."""
        self._cut(reason)
        self._stop.set()

    def run(self) -> RunState:
        session = watch = None
        try:
            self._start_rig()
            session = self._connect()
            if session is not None:
                watch = session.liveliness().declare_subscriber(
                    self.keys.alive("*"), self._on_alive, history=True)
                if self._rig_up(session):
                    self._rig_is_up(session)
        finally:
            self._stop_all()
            if watch is not None:
                watch.undeclare()
            if session is not None:
                self._ended(session)
                session.close()
        return self.state

    def _rig_up(self, session: Any) -> bool:
        """Wait for the rig's processes (False: the run failed)."""
        return self._await("gateway", session) and self._await("emulator", session)

    def _rig_is_up(self, session: Any) -> None:
        """The gateway and the emulator are up: start the controller and play the scenario."""
        if self._controller_up(session):
            self._play(session)

    def _ended(self, session: Any) -> None:
        """Every process it started has stopped; ``session`` is still open. On one host, the
        records are in the run folder already."""

    # -- processes ------------------------------------------------------------------------------

    def _spawn(self, name: str, *extra: str) -> Child:
        cmd = [sys.executable, "-m", "rig.cli.main", name, *self.base_args, *extra]
        log = self.folder / LOGS / f"{name}.log"
        with log.open("a") as out:  # the child keeps its own copy of the descriptor
            popen = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT,
                                     env={**os.environ, PARENT_ENV: str(os.getpid())})
        child = Child(name, popen, log)
        self.state.children.append(child)
        return child

    def _start_rig(self) -> None:
        """The gateway and the emulator, and with them flexhil's controller and the console:
        their start-up (imports, the fit worker) overlaps the rig's, and they wait up to
        START_TIMEOUT_S for the gateway to listen."""
        f = self.folder
        self._spawn("gateway", "--quiet", "--summary", str(f / "gateway.json"),
                    "--bus-log", str(self.state.bus_log))
        self._spawn("emulator", "--quiet", "--zenoh", "--trace", str(f / "truth.csv"),
                    "--summary", str(f / "emulator.json"))
        if self.plays and self.cfg["controller"]["kind"] != "external":
            self._start_controller_and_console("--set", f"link.connect_timeout_s={START_TIMEOUT_S}")

    def _start_controller_and_console(self, *extra: str) -> None:
        """flexhil's controller, and the console, which plays once the controller is alive."""
        self._start_controller(*extra)
        self._console = self._spawn_console("--after", "controller", *extra)

    def _start_controller(self, *extra: str) -> None:
        n = len(self.state.controller_files) + 1
        trace, summary = self.folder / f"controller-{n}.csv", self.folder / f"controller-{n}.json"
        self.state.controller_files.append((trace, summary))
        self._spawn("controller", "--quiet", "--trace", str(trace), "--summary", str(summary),
                    "--events", str(self.folder / f"controller-{n}-events.csv"),  # hil replay
                    *extra)

    def _controller_up(self, session: Any) -> bool:
        """Start flexhil's controller (builtin or python kind) and wait for it, or wait for an
        external one's first HEARTBEAT_CONTROLLER on the rig bus (False: the run failed)."""
        if self.cfg["controller"]["kind"] != "external":
            if self._console is None:  # not started with the rig (a remote one)
                self._start_controller_and_console()
            return self._await("controller", session)
        wait_s = self.cfg["controller"]["external_wait_s"]
        self.tell(f"hil run: waiting up to {wait_s:g} s for the external controller (its "
                  f"HEARTBEAT_CONTROLLER, 0x{HEARTBEAT_ID:X}, on the rig bus)")
        bus = open_bus(self.cfg["bus"])
        try:
            end = time.monotonic() + wait_s
            while not (self._stop.is_set() or self._failed()):
                frame = bus.recv(POLL_S)
                if frame is not None and frame.arbitration_id == HEARTBEAT_ID:
                    return True
                if time.monotonic() > end:
                    self.stop(f"no external controller: no HEARTBEAT_CONTROLLER on the rig bus "
                              f"within {wait_s:g} s (controller.external_wait_s)")
        finally:
            bus.shutdown()
        return False

    def _spawn_console(self, *extra: str) -> Child:
        """The scripted console, playing the scenario's own file (wherever it is) once it is
        alive."""
        script = str(self.scenario.path or self.scenario.name)
        return self._spawn("console", "--script", script, "--log",
                           str(self.folder / "console.json"), *extra)

    def _live(self) -> list[Child]:
        return [c for c in self.state.children if not c.retired]

    # -- watching -------------------------------------------------------------------------------

    def _on_alive(self, sample: Any) -> None:
        """A liveliness token appeared or went (Zenoh's thread)."""
        name = str(sample.key_expr).rsplit("/", 1)[-1]
        put, gone = self._seen.get(name, (0.0, 0.0))
        now = time.monotonic()
        self._seen[name] = (put, now) if str(sample.kind).endswith("DELETE") else (now, gone)

    def _silent(self, child: Child) -> bool:
        """Its token appeared after it started and went since (the token a killed predecessor
        leaves is not its own)."""
        put, gone = self._seen.get(child.name, (0.0, 0.0))
        return child.started_mono <= put < gone

    def _failed(self, ended_ok: tuple[str, ...] = ()) -> bool:
        """True (the run cut short, the reason told) when a process it started has died or
        stopped answering; a process in ``ended_ok`` may end, with exit status 0."""
        for child in self._live():
            code = child.popen.poll()
            if code is None and child.name not in ended_ok and self._silent(child):
                self._fail(child, "stopped answering (its liveliness token is gone)")
                return True
            if code is not None and not (code == 0 and child.name in ended_ok):
                self._fail(child, f"ended with exit status {_status(code)}")
                return True
        return False

    def _fail(self, child: Child, what: str) -> None:
        at = "" if self.state.t0_wall is None else \
            f" {time.time() - self.state.t0_wall:.1f} s into the scenario"
        self._cut(f"the {child.name} {what}{at}")
        tail = child.tail()
        self.tell(f"{self.who}: {self.state.reason}; "
                  + (f"the last lines of {child.log}:" if tail else f"{child.log} is empty"))
        for line in tail:
            self.tell(f"  {line}")
        self._stop.set()

    def _cut(self, reason: str) -> None:
        if not self.state.cut_short:
            self.state.cut_short, self.state.reason = True, reason

    def _connect(self) -> Any:
        """A session to the gateway once it listens (None when the run failed before)."""
        end = time.monotonic() + START_TIMEOUT_S
        while not (self._stop.is_set() or self._failed()):
            try:
                return client_session(self.cfg, self.who, 1.0, self.role)
            except LinkError as err:
                if time.monotonic() > end:
                    self.stop(f"the gateway is not reachable ({err})")
        return None

    def _await(self, name: str, session: Any, ended_ok: tuple[str, ...] = (),
               missing: str | None = None) -> bool:
        """Wait for ``alive/<name>`` while watching every process (False: the run failed, with
        ``missing`` as the reason when the token never came)."""
        end = time.monotonic() + START_TIMEOUT_S
        while not (self._stop.is_set() or self._failed(ended_ok)):
            if wait_alive(session, self.keys.alive(name), 0.25):
                return True
            if time.monotonic() > end:
                self.stop(missing or f"the {name} did not come up within {START_TIMEOUT_S:g} s "
                                     f"(see {self.folder / 'logs'})")
        return False

    # -- the scenario ---------------------------------------------------------------------------

    def _play(self, session: Any) -> None:
        console = self._console or self._spawn_console()
        if not self._await("console", session):
            return
        _renice(console.popen.pid, BACKGROUND_NICE)  # now that it has started up
        t0 = time.time()
        self.state.t0_wall = t0
        self._started(session, t0)
        restarts = sorted((e for e in self.scenario.events if e.kind == "controller_restart"),
                          key=lambda e: e.at_s)
        while console.popen.poll() is None and not self._stop.wait(POLL_S):
            if self._failed(ended_ok=("console",)):
                return
            t = time.time() - t0
            if restarts and restarts[0].at_s <= t:
                self._restart_controller(restarts.pop(0).value, t, session)
            if self.progress:
                self.progress(min(1.0, t / self.scenario.duration_s))
        self._failed(ended_ok=("console",))

    def _started(self, session: Any, t0: float) -> None:
        """The scenario started at ``t0`` (wall time [s]): nothing more to note on one host."""

    def _restart_controller(self, down_s: float, at_s: float, session: Any) -> None:
        """Kill the controller, wait ``down_s`` (and for its token to go), start a new one and
        wait for it to come up, watching every process meanwhile."""
        child = next((c for c in reversed(self._live()) if c.name == "controller"), None)
        if child is None:  # an external controller: not this run's to restart (refused before)
            return
        child.retired = True
        child.popen.send_signal(signal.SIGKILL)
        child.popen.wait(STOP_TIMEOUT_S)
        killed = time.monotonic()
        self.state.restarts.append({"at_s": at_s, "kind": "controller_restart", "value": down_s})
        end = killed + max(down_s, START_TIMEOUT_S)
        while not (self._stop.is_set() or self._failed(ended_ok=("console",))):
            put, gone = self._seen.get("controller", (0.0, 0.0))
            now = time.monotonic()
            if now >= killed + down_s and (gone > put or now > end):
                self._start_controller()
                self._await("controller", session, ended_ok=("console",))
                return
            self._stop.wait(POLL_S)

    def _stop_all(self) -> None:
        """SIGTERM to every process still running, all at once (the run ends when the slowest
        has stopped, not after the sum), then SIGKILL to any not ended within STOP_TIMEOUT_S."""
        running = [c for c in self.state.children if c.popen.poll() is None]
        for child in running:
            child.popen.send_signal(signal.SIGTERM)
        end = time.monotonic() + STOP_TIMEOUT_S
        for child in running:
            try:
                child.popen.wait(max(0.0, end - time.monotonic()))
            except subprocess.TimeoutExpired:
                child.popen.kill()
                child.popen.wait()


def _status(code: int) -> str:
    """An exit status as a user reads it: the code, or the signal that ended the process."""
    if code < 0:
        try:
            return f"{code} ({signal.Signals(-code).name})"
        except ValueError:
            return str(code)
    return str(code)


def _renice(pid: int, nice: int) -> None:
    """Every thread of process ``pid`` to ``nice`` (Linux's nice is per thread; threads it
    starts later inherit it); nothing when it has ended (the watch tells)."""
    try:
        threads = os.listdir(f"/proc/{pid}/task")
    except OSError:
        threads = [str(pid)]
    for tid in threads:
        try:
            os.setpriority(os.PRIO_PROCESS, int(tid), nice)
        except OSError:
            pass
