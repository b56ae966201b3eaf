"""The rig of one test (fixture ``hil_rig``): ``hil`` processes started on the test's own ports,
waited for on their liveliness tokens, driven through the link as the console would, and all
stopped at the end whatever happened; or a whole ``hil run`` of a scenario (:meth:`HilRig.run`).
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from protocol.errors import HilError
from protocol.link import FaultAck, FaultCommand, LinkKeys
from protocol.operator import decode_telemetry, encode_ref
from protocol.sessions import client_session, direct_callback, wait_alive
from rig.console.faults import send_fault
from rig.process import PARENT_ENV, stop_child
from rig.testing.setup import HilConfig, RunResult

SITE = ("gateway", "emulator", "controller")
START_TIMEOUT_S = 30.0
STOP_TIMEOUT_S = 20.0
ARGS = {"gateway": ("--quiet",), "emulator": ("--quiet", "--zenoh"), "controller": ("--quiet",)}


class RigError(HilError):
    """A process of the test's rig did not come up or ended early (its log's tail attached)."""


class HilRig:
    """Processes of one test, in ``workdir`` (logs ``<name>.log``)."""

    def __init__(self, setup: HilConfig, workdir: Path,
                 on_replay: Callable[[str], None] = print) -> None:
        self.setup, self.workdir, self.on_replay = setup, workdir, on_replay
        self.cfg = setup.cfg
        self.keys = LinkKeys.from_channel(f"hil/{self.cfg['rig']['name']}")
        self.procs: dict[str, subprocess.Popen] = {}
        self._session: Any = None
        self._telemetry: dict[str, Any] | None = None
        self._got_telemetry = threading.Event()

    # -- processes ------------------------------------------------------------------------------

    def start(self, *names: str, args: dict[str, list[str]] | None = None) -> HilRig:
        """Start ``names`` (default gateway, emulator, controller) in that order, each once its
        predecessor is alive; ``args``: more arguments per process."""
        for name in names or SITE:
            extra = [*ARGS.get(name, ()), *(args or {}).get(name, [])]
            self.procs[name] = self._spawn(name, extra)
            self.wait_alive(name)
        return self

    def _spawn(self, name: str, extra: list[str]) -> subprocess.Popen:
        cmd = [sys.executable, "-m", "rig.cli.main", name, "--config", str(self.setup.path),
               *self.setup.set_args(), *extra]
        with self.log(name).open("w") as out:
            return subprocess.Popen(cmd, cwd=self.setup.folder, stdout=out,
                                    stderr=subprocess.STDOUT,
                                    env={**os.environ, PARENT_ENV: str(os.getpid())})

    def log(self, name: str) -> Path:
        return self.workdir / f"{name}.log"

    def wait_alive(self, name: str, timeout_s: float = START_TIMEOUT_S) -> None:
        """Return once ``alive/<name>`` is there; RigError when the process ends first or
        ``timeout_s`` [s] passes."""
        proc = self.procs[name]
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if proc.poll() is not None:
                raise RigError(f"hil {name} ended ({proc.returncode}) before it was alive:\n"
                               + self.log(name).read_text(errors="replace")[-2000:])
            session = self._client()
            if session is not None and wait_alive(session, self.keys.alive(name), 0.5):
                return
        raise RigError(f"hil {name}: no {self.keys.alive(name)} within {timeout_s:g} s")

    def _client(self) -> Any:
        """A Zenoh session to the test's gateway once it listens (None before)."""
        if self._session is None:
            try:
                self._session = client_session(self.cfg, "hil_rig", 0.5)
            except HilError:
                time.sleep(0.1)
                return None
            self._session.declare_subscriber(self.keys.telemetry("controller"),
                                             direct_callback(self._on_telemetry))
        return self._session

    def stop(self, name: str) -> int:
        """SIGTERM to ``name`` and its exit status (SIGKILL after STOP_TIMEOUT_S)."""
        return stop_child(self.procs[name], STOP_TIMEOUT_S)

    def stop_all(self) -> None:
        """Stop every process still running, the last started first, and close the session."""
        if self._session is not None:
            self._session.close()
            self._session = None
        for name in reversed(list(self.procs)):
            self.stop(name)

    # -- driving it -----------------------------------------------------------------------------

    def reference(self, r_rad: float) -> None:
        """Send the operator's tip reference [rad] (as the console does, over the link)."""
        self._require_session().put(self.keys.ref, encode_ref(r_rad))

    def fault(self, kind: str, value: float, frame_id: int | None = None,
              timeout_s: float = 10.0) -> FaultAck:
        """Inject a fault (as ``hil fault``) and return its acknowledgement."""
        cmd = FaultCommand(kind, value, frame_id)
        return send_fault(self._require_session(), self.keys, cmd, timeout_s)

    def telemetry(self, timeout_s: float = 5.0) -> dict[str, Any]:
        """The controller's newest telemetry (waits up to ``timeout_s`` [s] for the first)."""
        self._require_session()
        if not self._got_telemetry.wait(timeout_s):
            raise RigError(f"no controller telemetry within {timeout_s:g} s")
        assert self._telemetry is not None
        return dict(self._telemetry)

    def _on_telemetry(self, sample: Any) -> None:
        try:
            self._telemetry = decode_telemetry(bytes(sample.payload.to_bytes()))
        except ValueError:
            return
        self._got_telemetry.set()

    def _require_session(self) -> Any:
        session = self._client()
        if session is None:
            raise RigError("the test's gateway is not reachable: start() the rig first")
        return session

    # -- a whole run ----------------------------------------------------------------------------

    def run(self, scenario: str | Path, *sets: str, runs: Path | None = None,
            stall_replays: int = 0) -> RunResult:
        """A ``hil run`` of ``scenario`` on the test's ports (every process started and stopped
        by it; not together with :meth:`start`), ``sets`` as ``--set`` items. A run during
        which the host stopped the rig for longer than it absorbs (RunResult.host_stall_s)
        judges nothing: it is played again, up to ``stall_replays`` times, each replay told to
        ``on_replay`` (the plugin lists them in the terminal summary)."""
        from rig.runs.pipeline import run_hil

        if any(p.poll() is None for p in self.procs.values()):
            raise RigError("hil_rig.run() starts its own processes: stop_all() first")
        setup = self.setup.with_sets(*sets)
        scen = setup.scenario(str(scenario), sets)
        root = (runs or self.workdir / "runs").resolve()

        def play() -> RunResult:
            with contextlib.chdir(setup.folder):  # its processes run in the rig folder
                return RunResult(*run_hil(scen, setup.cfg, str(setup.path), setup.overrides,
                                          root))

        result = play()
        for _ in range(stall_replays):
            if result.host_stall_s is None:
                break
            self.on_replay(f"{scen.name}: played again after {result.host_stall} "
                           f"({result.folder})")
            result = play()
        return result
