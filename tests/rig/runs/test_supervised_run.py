"""``hil run`` supervises its processes (rig.runs.orchestrator): one that dies ends the run at
once, named, with the run folder still written and exit 3; killing ``hil run`` itself leaves
nothing running. Real processes on the test's own port and endpoint; the figures (how long after
the kill the run noticed and ended) are printed for the closing note, not bounded, except that a
start-up failure is told before the start-up wait could have run out (a ``realtime`` test)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh

from protocol.sessions import session_config, wait_alive
from rig.runs.orchestrator import START_TIMEOUT_S
from tests.conftest import REPO, realtime
from tests.nodes import RIG, endpoint_of

pytestmark = [pytest.mark.timeout(240), pytest.mark.slow, pytest.mark.rig]
SCENARIO_S = 34.0  # paper-nominal
KILL_AT_S = 5.0  # into the scenario: after the first move's start, before its window ends


def start_run(port: int, runs: Path, *extra: str, scenario: str = "paper-nominal"
              ) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "rig.cli.main", "run", scenario, "--runs", str(runs),
           "--set", f"bus.port={port}", "--set", f"link.endpoint={endpoint_of(port)}", *extra]
    return subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


def descendants(pid: int) -> set[int]:
    """Every process below ``pid`` (children, their children, ...), from /proc."""
    parent_of = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as fh:
                    parent_of[int(entry)] = int(fh.read().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
    found, frontier = set(), {pid}
    while frontier:
        frontier = {p for p, parent in parent_of.items() if parent in frontier} - found
        found |= frontier
    return found


def trace_column(path: Path, name: str) -> np.ndarray:
    from rig.records import trace

    return trace.read(path)[name]


def alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return False


def wait_scenario_start(run: subprocess.Popen, port: int, timeout_s: float = 60.0) -> None:
    """Return once the scripted console plays the scenario: it declares its liveliness token
    then (after the controller's: hil console --after controller). Fails with what ``hil run``
    printed when it ended first or the wait ran out."""
    end = time.monotonic() + timeout_s
    session = None
    try:
        while time.monotonic() < end and run.poll() is None:
            if session is None:
                try:
                    session = zenoh.open(session_config([endpoint_of(port)], listen=False,
                                                        connect_timeout_s=0.5))
                except zenoh.ZError:
                    time.sleep(0.1)
                    continue
            if wait_alive(session, RIG.alive("console"), 0.5):
                return
    finally:
        if session is not None:
            session.close()
    ended = run.poll()
    run.kill()
    out, err = run.communicate(timeout=30)
    what = (f"hil run ended (exit {ended}) before" if ended is not None else
            f"hil run did not start the scenario within {timeout_s:g} s; it was")
    pytest.fail(f"{what} the console's token was seen; it printed:\n{out[-2000:]}"
                f"\n{err[-4000:]}")


def child_pid(run: subprocess.Popen, name: str, timeout_s: float = 60.0) -> int:
    """The pid of ``hil NAME`` started by ``run``, once it is there."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        for pid in descendants(run.pid):
            try:
                cmd = open(f"/proc/{pid}/cmdline").read().split("\0")
            except OSError:
                continue
            if "rig.cli.main" in cmd and cmd[cmd.index("rig.cli.main") + 1:][:1] == [name]:
                return pid  # the subcommand, not an argument (the console's --after controller)
        time.sleep(0.1)
    pytest.fail(f"no hil {name} under hil run within {timeout_s} s")


@pytest.mark.parametrize("name", ["gateway", "emulator", "controller", "console"])
def test_a_process_killed_mid_run_ends_it_named_with_the_folder_written(name, port, tmp_path):
    run = start_run(port, tmp_path)
    try:
        wait_scenario_start(run, port)
        time.sleep(KILL_AT_S)  # into the scenario
        below = descendants(run.pid)
        os.kill(child_pid(run, name), signal.SIGKILL)
        killed = time.monotonic()
        while any(alive(pid) for pid in below) and time.monotonic() < killed + 60:
            time.sleep(0.05)
        stopped_s = time.monotonic() - killed
        _, err = run.communicate(timeout=120)
        ended_s = time.monotonic() - killed
    finally:
        run.kill()
    print(err)
    assert run.returncode == 3, "incomplete"
    assert f"hil run: the {name} ended with exit status -9 (SIGKILL)" in err
    assert "Traceback" not in err
    (folder,) = tmp_path.glob("paper-nominal-*")
    metrics = json.loads((folder / "metrics.json").read_text())
    assert metrics["cut_short"] and metrics["reason"].startswith(f"the {name} ended")
    assert not metrics["passed"]
    for made in ("trace.csv", "report.html", "bus.log", "run.json"):
        assert (folder / made).stat().st_size > 0, made
    scored = [m["start_s"] for m in metrics["moves"]]
    assert all(start < KILL_AT_S for start in scored), "a move after the kill was scored"
    assert not any(alive(pid) for pid in below), "nothing outlives the run"
    print(f"KILL MATRIX {name}: every process stopped {stopped_s:.1f} s after the kill, hil run "
          f"ended (evaluated, report written) {ended_s:.1f} s after it, exit "
          f"{run.returncode}, files {sorted(p.name for p in folder.iterdir())}")
    assert ended_s < SCENARIO_S - KILL_AT_S, "the run went on after the process died"


def test_killing_hil_run_itself_leaves_nothing_running(port, tmp_path):
    run = start_run(port, tmp_path)
    try:
        child_pid(run, "console")
        end = time.monotonic() + 60.0  # the controller starts its fit worker once it is up
        while len(below := descendants(run.pid)) < 5 and time.monotonic() < end:
            time.sleep(0.1)
        assert len(below) >= 5, "gateway, emulator, controller (and its fit worker), console"
        run.kill()
        run.wait(10)
        end = time.monotonic() + 20.0  # a loaded host takes seconds to end a Zenoh process
        while (left := {pid for pid in below if alive(pid)}) and time.monotonic() < end:
            time.sleep(0.1)
    finally:
        run.kill()
    assert not left, f"still running 20 s after hil run was killed: {sorted(left)}"


def test_metrics_of_a_trace_cut_short_score_only_the_moves_it_holds():
    """A trace that ends 15 s into paper-nominal (a process died, Ctrl-C): the first move is
    scored, the two after it are listed as not completed, nothing indexes past the trace."""
    from rig import config, scenario
    from rig.runs import metrics
    from rig.runs.sil import simulate

    scen = scenario.load("paper-nominal")
    result = simulate(scen.config(config.load(REPO / "hil.toml")), scen)
    cut = {name: column[:round(15.0 / 0.002)] for name, column in result.trace.items()}
    body = metrics.compute(cut, result.locks, result.events, scen, result.cfg, result.restarts)
    assert [m["start_s"] for m in body["moves"]] == [1.0]
    assert [m["start_s"] for m in body["incomplete_moves"]] == [12.0, 23.0]
    figures = metrics.summary(body)
    checked = metrics.check(scen.expectations, figures, "sil")
    assert all(x["ok"] for x in checked if x["metric"].startswith(("omega", "tau")))


def test_a_sil_run_stopped_by_a_signal_keeps_what_was_simulated(tmp_path):
    """The signal handler's flag (rig.process.Interrupts) stops the simulation at its next tick;
    the folder holds the partial run, cut short, without the comparison run."""
    from rig import config, scenario
    from rig.runs.pipeline import run_sil

    class StopAt:
        def __init__(self, ticks: int) -> None:
            self.left, self.interrupted = ticks, None

        def __call__(self) -> bool:
            self.left -= 1
            if self.left < 0:
                self.interrupted = "SIGINT"
            return self.interrupted is not None

    scen = scenario.load("payload-change")
    body, folder = run_sil(scen, config.load(REPO / "hil.toml"), tmp_path,
                           interrupts=StopAt(round(14.0 / 0.002)))
    assert body["cut_short"] and body["reason"] == "interrupted by SIGINT"
    assert not body["passed"] and "comparison" not in body
    assert [m["start_s"] for m in body["moves"]] == [1.0]
    for made in ("metrics.json", "trace.csv", "report.html"):
        assert (folder / made).stat().st_size > 0


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_an_interrupted_run_keeps_its_results(sig, port, tmp_path):
    """The scenario is a file kept elsewhere, named like a bundled one but with its own first
    move (0.3 rad, not 0.5): the console plays that file's moves, not the bundled ones."""
    own = tmp_path / "elsewhere" / "mine.toml"
    own.parent.mkdir()
    own.write_text((REPO / "scenarios" / "paper-nominal.toml").read_text().replace(
        "to_rad = 0.5", "to_rad = 0.3", 1))
    run = start_run(port, tmp_path, scenario=str(own))
    try:
        wait_scenario_start(run, port)
        time.sleep(KILL_AT_S)
        below = descendants(run.pid)
        run.send_signal(sig)
        _, err = run.communicate(timeout=120)
    finally:
        run.kill()
    assert run.returncode == 3 and "Traceback" not in err
    (folder,) = tmp_path.glob("paper-nominal-*")
    metrics = json.loads((folder / "metrics.json").read_text())
    assert metrics["cut_short"] and metrics["reason"] == f"interrupted by {sig.name}"
    for made in ("trace.csv", "report.html", "bus.log", "truth.csv"):
        assert (folder / made).stat().st_size > 0, made
    assert not any(alive(pid) for pid in below)
    played = trace_column(folder / "trace.csv", "reference_rad")
    assert abs(np.nanmax(played) - 0.3) < 1e-9, "the file's own move was played"


@realtime("told within START_TIMEOUT_S (30 s) of the start: a host so loaded that starting "
          "hil run and its gateway takes as long")
def test_a_start_up_failure_is_told_at_once_with_the_child_s_own_error(port, tmp_path):
    """The link endpoint's port is taken: the gateway says so and exits; hil run reports that
    line as soon as it exits (it used to wait START_TIMEOUT_S, 30 s, then print a traceback).
    The old wait only began once the gateway was started, so a run that waits for it cannot
    end within START_TIMEOUT_S of its own start; one that does not ends after the start-up of
    its processes (~2-10 s here)."""
    import socket

    host, busy = endpoint_of(port).removeprefix("tcp/").split(":")
    with socket.socket() as taken:
        taken.bind((host, int(busy)))
        taken.listen()
        start = time.monotonic()
        run = start_run(port, tmp_path)
        _, err = run.communicate(timeout=60)
        told_s = time.monotonic() - start
    print(err, f"told after {told_s:.1f} s")
    assert told_s < START_TIMEOUT_S, f"told after {told_s:.1f} s: the start-up wait ran out"
    assert run.returncode == 3 and "Traceback" not in err
    assert "hil run: the gateway ended with exit status 1" in err
    assert "error: gateway: cannot listen on" in err and "Address already in use" in err
    (folder,) = tmp_path.glob("paper-nominal-*")
    assert json.loads((folder / "metrics.json").read_text())["cut_short"]
    assert (folder / "report.html").stat().st_size > 0
