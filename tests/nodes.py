"""The ``hil`` processes of one test: started on the test's own bus port and Zenoh endpoint,
waited for on their liveliness tokens (``hil/<rig>/alive/<name>``) rather than for a fixed time,
and all stopped when the test ends, whatever happened in it."""

from __future__ import annotations

import subprocess
import time
from pathlib import Path
from typing import Any

import pytest
import zenoh

from protocol.link import LinkKeys
from protocol.sessions import session_config, wait_alive
from rig.process import stop_child

RIG = LinkKeys("bench1")  # hil.toml rig.name
STOP_TIMEOUT_S = 20.0


def endpoint_of(port: int) -> str:
    """A Zenoh TCP endpoint private to the test owning udp ``port``."""
    return f"tcp/127.0.0.1:{port - 20000}"


class Nodes:
    """Starts ``hil`` processes with :func:`tests.conftest.start_hil` and stops them all."""

    def __init__(self, port: int, tmp_path: Path, start_hil: Any) -> None:
        self.port, self.tmp_path, self._start_hil = port, tmp_path, start_hil
        self.endpoint = endpoint_of(port)
        self.procs: list[subprocess.Popen] = []
        self._session: Any = None

    def start(self, command: str, *args: str, alive: bool = True,
              timeout_s: float = 30.0) -> subprocess.Popen:
        """Start ``hil COMMAND ARGS`` (output to ``<tmp>/<command>.log``); with ``alive``, return
        once its liveliness token ``alive/<command>`` is there (the test fails if the process
        ends first or ``timeout_s`` passes)."""
        proc = self._start_hil(command, *args, "--set", f"link.endpoint={self.endpoint}",
                               port=self.port, log=self.log(command))
        self.procs.append(proc)
        if alive:
            self.wait_alive(command, proc, timeout_s)
        return proc

    def log(self, command: str) -> Path:
        return self.tmp_path / f"{command}.log"

    def wait_alive(self, name: str, proc: subprocess.Popen, timeout_s: float) -> None:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if proc.poll() is not None:
                pytest.fail(f"hil {name} ended ({proc.returncode}) before it was alive:\n"
                            + self.log(name).read_text()[-2000:])
            session = self._client()
            if session is not None and wait_alive(session, RIG.alive(name), 0.5):
                return
        pytest.fail(f"hil {name}: no {RIG.alive(name)} within {timeout_s} s")

    def alive(self, name: str, timeout_s: float) -> bool:
        """Whether ``alive/<name>`` is there within ``timeout_s`` [s] (the gateway listening)."""
        session = self._client()
        return session is not None and wait_alive(session, RIG.alive(name), timeout_s)

    def _client(self) -> Any:
        """A Zenoh session to the test's gateway, once it listens (None before)."""
        if self._session is None:
            try:
                self._session = zenoh.open(session_config([self.endpoint], listen=False,
                                                          connect_timeout_s=0.5))
            except zenoh.ZError:
                time.sleep(0.1)
        return self._session

    def stop(self, proc: subprocess.Popen) -> int:
        """Ask ``proc`` to stop (SIGTERM), wait for it (kill it after STOP_TIMEOUT_S)."""
        return stop_child(proc, STOP_TIMEOUT_S)

    def stop_all(self) -> None:
        """Stop every process still running, the last started first."""
        if self._session is not None:
            self._session.close()
            self._session = None
        for proc in reversed(self.procs):
            self.stop(proc)
