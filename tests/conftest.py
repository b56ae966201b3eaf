"""Shared fixtures: a private udp_multicast port per test, the test's own bus node, a pair of
Zenoh sessions, the ``hil`` processes of a test (tests.nodes), and the retry marker of the tests
that measure real time."""

from __future__ import annotations

import itertools
import os
import subprocess
import sys
import time
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import can
import pytest
import tomli_w

from protocol.bus import open_bus
from rig import config
from tests.nodes import Nodes

REPO = Path(__file__).resolve().parents[1]
DATA = REPO.parent / "shared" / "data"  # the reference traces beside the clone, with their truths
_WORKER = int(os.environ.get("PYTEST_XDIST_WORKER", "gw0")[2:] or 0)  # pytest -n: gw0, gw1, ...
_ports = itertools.count(41000 + (_WORKER % 6) * 4000 + (os.getpid() % 100) * 20)
"""Up to six xdist workers have 4000 ports each; two sessions on one host differ by pid."""


_RERUN_WHY: list[tuple[str, str]] = []
"""(test, first line of its failure) of every rerun attempt, for the terminal summary."""


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Tests that start the rig's clock processes (marker ``rig``, or the ``nodes`` fixture) go
    to one xdist group, so that ``-n 2 --dist loadgroup`` runs them one after another: two rigs'
    SCHED_FIFO gateway and emulator loops want more than this host's two cores, and a normally
    scheduled controller beside them then gets none (it did not come up within 30 s)."""
    for item in items:
        if item.get_closest_marker("rig") or "nodes" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.xdist_group("rig"))


def pytest_runtest_logreport(report: pytest.TestReport) -> None:
    if report.outcome == "rerun":
        crash = getattr(report.longrepr, "reprcrash", None)
        why = crash.message if crash is not None else str(report.longrepr)
        _RERUN_WHY.append((report.nodeid, " ".join(why.split())[:400]))


def pytest_terminal_summary(terminalreporter: Any) -> None:
    """Why each rerun test failed before its rerun (-rR names it, without the reason)."""
    if _RERUN_WHY:
        terminalreporter.section("why each rerun attempt failed")
        for nodeid, why in _RERUN_WHY:
            terminalreporter.line(f"{nodeid}: {why}")


@pytest.fixture
def port() -> int:
    """A udp_multicast port no other test of this session uses (buses are separated by port)."""
    return next(_ports)


@pytest.fixture
def fresh_port():
    """A function returning another private port at each call."""
    return lambda: next(_ports)


def realtime(reason: str) -> Callable[[Callable], Callable]:
    """Marks a test that measures real time (marker ``realtime``) and runs it up to three times:
    this VM's host stalls every process for 10-300 ms a few times a second (``hil bench clock``),
    which now and then breaks a 2 ms loop for one attempt; ``reason`` says what a stall breaks.
    A test that fails three times in a row fails."""
    def mark(test: Callable) -> Callable:
        return pytest.mark.flaky(reruns=2, reruns_delay=2)(pytest.mark.realtime(reason)(test))
    return mark


@pytest.fixture
def nodes(port: int, tmp_path: Path):
    """The test's ``hil`` processes (tests.nodes.Nodes), all stopped when it ends."""
    started = Nodes(port, tmp_path, start_hil)
    yield started
    started.stop_all()


@pytest.fixture
def bus_cfg(port: int) -> dict:
    return {**config.load(REPO / "hil.toml")["bus"], "port": port}


@pytest.fixture
def zenoh_pair(port: int):
    """(rig, console): a listening Zenoh session and a client of it, on a private port."""
    import zenoh

    from protocol.sessions import session_config

    endpoint = f"tcp/127.0.0.1:{port - 20000}"
    rig = zenoh.open(session_config([endpoint], listen=True))
    console = zenoh.open(session_config([endpoint], listen=False))
    yield rig, console
    console.close()
    rig.close()


@pytest.fixture
def test_bus(bus_cfg: dict):
    """The test process's own node on the rig bus."""
    bus = open_bus(bus_cfg)
    yield bus
    bus.shutdown()


def first_moves(name: str, moves: int, folder: Path) -> Path:
    """A file of bundled scenario ``name`` cut before its move number ``moves`` + 1 (its
    duration ends where that move would start): the same plant, link, moves and expectations in
    less time, for a test of a mechanism that needs a tuned move, not the whole regression case."""
    body = tomllib.loads((REPO / "scenarios" / f"{name}.toml").read_text())
    body["scenario"]["duration_s"] = body["moves"][moves]["at_s"]
    body["scenario"]["name"] = f"{name}-first-{moves}"
    body["moves"] = body["moves"][:moves]
    path = folder / f"{name}-first-{moves}.toml"
    path.write_text(tomli_w.dumps(body))
    return path


def start_hil(*args: str, port: int, log: Path) -> subprocess.Popen:
    """Start ``hil ARGS --set bus.port=PORT`` as a separate process, output to ``log``."""
    cmd = [sys.executable, "-m", "rig.cli.main", *args, "--set", f"bus.port={port}"]
    fh = open(log, "w")  # noqa: SIM115 - owned by the process
    return subprocess.Popen(cmd, cwd=REPO, stdout=fh, stderr=subprocess.STDOUT)


def wait_for_frame(bus: can.BusABC, frame_id: int, timeout_s: float = 20.0) -> can.Message:
    """The first frame with ``frame_id`` heard on ``bus`` (fails the test on timeout)."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        frame = bus.recv(0.1)
        if frame is not None and frame.arbitration_id == frame_id:
            return frame
    pytest.fail(f"no frame 0x{frame_id:X} within {timeout_s} s")


def stop(proc: subprocess.Popen, timeout_s: float = 20.0) -> int:
    """Ask ``proc`` to stop (SIGTERM) and wait for it."""
    if proc.poll() is None:
        proc.terminate()
    return proc.wait(timeout_s)
