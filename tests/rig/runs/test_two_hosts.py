"""The rig and the console on two hosts: two network namespaces joined by a veth pair (made and
removed here; skipped where namespaces cannot be made), ``hil rig`` in one and ``hil run --rig``
of paper-nominal's first two moves in the other over mutual TLS, each host holding only its own
keys.

It checks the run's expectations on rig time, that nothing was lost, that the link's traffic went
over the veth, and that the rig service stops cleanly; the figures are printed (-s shows them).
"""

from __future__ import annotations

import json
import shutil
import signal
import subprocess
import sys
import time
import tomllib
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest
import tomli_w

from rig import scenario
from rig.config import locate
from rig.security.keys import HOST_FILES
from tests.conftest import first_moves

pytestmark = [pytest.mark.hil, pytest.mark.slow]
RIG_ADDRESS, CONSOLE_ADDRESS = "10.77.0.1", "10.77.0.2"
ENDPOINT = f"tls/{RIG_ADDRESS}:7447"
RIG_UP_S = 60.0


def _ip(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["ip", *args], capture_output=True, text=True)


@pytest.fixture
def hosts() -> Iterator[tuple[str, str]]:
    """(rig, console) namespaces joined by a veth pair, the rig's with a multicast route on lo
    for its bus."""
    tag = uuid.uuid4().hex[:6]
    rig, console = f"hilrig-{tag}", f"hilcon-{tag}"
    made = _ip("netns", "add", rig)
    if made.returncode != 0:
        pytest.skip(f"cannot create a network namespace here: {made.stderr.strip()}")
    _ip("netns", "add", console)
    try:
        steps = [("link", "add", "veth-rig", "netns", rig, "type", "veth", "peer", "name",
                  "veth-con", "netns", console),
                 ("-n", rig, "addr", "add", f"{RIG_ADDRESS}/24", "dev", "veth-rig"),
                 ("-n", console, "addr", "add", f"{CONSOLE_ADDRESS}/24", "dev", "veth-con"),
                 ("-n", rig, "link", "set", "veth-rig", "up"),
                 ("-n", console, "link", "set", "veth-con", "up"),
                 ("-n", rig, "link", "set", "lo", "up"), ("-n", console, "link", "set", "lo", "up"),
                 ("-n", rig, "route", "add", "224.0.0.0/4", "dev", "lo")]
        for step in steps:
            done = _ip(*step)
            if done.returncode != 0:
                pytest.skip(f"cannot make the veth pair: ip {' '.join(step)}: {done.stderr}")
        yield rig, console
    finally:
        for name in (rig, console):
            for pid in _ip("netns", "pids", name).stdout.split():
                subprocess.run(["kill", "-9", pid], capture_output=True)
            _ip("netns", "del", name)


def _host_folder(root: Path, keys: Path, host: str) -> Path:
    """A host's folder: its keys (only its own files) and its hil.toml."""
    folder = root / host.split()[0]
    (folder / "keys").mkdir(parents=True)
    for name in HOST_FILES[host]:
        shutil.copy2(keys / name, folder / "keys" / name)
    cfg = tomllib.loads(locate(None).read_text())
    cfg["link"]["endpoint"] = ENDPOINT
    cfg["link"]["security"].update(mode="mtls", keys_dir="keys")
    (folder / "hil.toml").write_text(tomli_w.dumps(cfg))
    return folder


def _veth_bytes(namespace: str, device: str) -> tuple[int, int]:
    """(received, sent) bytes of ``device`` in ``namespace``."""
    stats = json.loads(_ip("-n", namespace, "-s", "-j", "link", "show", device).stdout)[0]
    return stats["stats64"]["rx"]["bytes"], stats["stats64"]["tx"]["bytes"]


def _exec(namespace: str, folder: Path, *args: str, **kwargs) -> subprocess.Popen:
    return subprocess.Popen(["ip", "netns", "exec", namespace, sys.executable, "-m",
                             "rig.cli.main", *args], cwd=folder, text=True, **kwargs)


def test_a_scenario_played_from_the_console_host_passes_on_rig_time(hosts, tmp_path: Path):
    rig_ns, console_ns = hosts
    made = subprocess.run([sys.executable, "-m", "rig.cli.main", "keys", "--out",
                           str(tmp_path / "keys"), "--hosts", RIG_ADDRESS],
                          capture_output=True, text=True)
    assert made.returncode == 0, made.stderr
    rig_host = _host_folder(tmp_path, tmp_path / "keys", "rig host")
    console_host = _host_folder(tmp_path, tmp_path / "keys", "console host")
    assert not (console_host / "keys" / "rig-key.pem").exists()
    assert not (rig_host / "keys" / "console-key.pem").exists()

    played = first_moves("paper-nominal", 2, tmp_path)  # the identifying move and a tuned one
    duration_s = scenario.load(str(played)).duration_s
    rig_log = (rig_host / "rig.log").open("w")
    service = _exec(rig_ns, rig_host, "rig", "--scenario", "paper-nominal", stdout=rig_log,
                    stderr=subprocess.STDOUT)
    try:
        end = time.monotonic() + RIG_UP_S
        while "serving on" not in (rig_host / "rig.log").read_text():
            assert service.poll() is None, (rig_host / "rig.log").read_text()
            assert time.monotonic() < end, "hil rig did not come up"
            time.sleep(0.2)
        before = _veth_bytes(console_ns, "veth-con")
        run = _exec(console_ns, console_host, "run", str(played), "--rig", ENDPOINT,
                    "--json", stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        out, err = run.communicate(timeout=240)
        after = _veth_bytes(console_ns, "veth-con")
    finally:
        service.send_signal(signal.SIGTERM)
        code = service.wait(30)
        rig_log.close()
    said = (rig_host / "rig.log").read_text()
    assert run.returncode == 0, err[-3000:]
    assert code == 0 and "stopped by SIGTERM" in said, said[-2000:]
    assert _ip("netns", "pids", rig_ns).stdout.split() == [], "the service left a process"

    summary = json.loads(out)
    assert summary["passed"] and all(x["ok"] for x in summary["expectations"])
    folder = Path(summary["run_folder"])
    metrics = json.loads((folder / "metrics.json").read_text())
    assert metrics["mode"] == "hil" and not metrics["cut_short"]
    assert metrics["bus"]["lost_frames"] == 0 and metrics["bus"]["bad_frames"] == 0
    assert metrics["bus"]["frames"] > 0.9 * duration_s / 0.002 * 3, "the rig's bus log, fetched"
    run_json = json.loads((folder / "run.json").read_text())
    assert run_json["t0_tick"] is not None, "evaluated on rig time"
    assert {"truth.csv", "bus.log", "emulator.json", "gateway.json"} <= \
        {p.name for p in folder.iterdir()}
    received, sent = after[0] - before[0], after[1] - before[1]
    assert received > 1e6 and sent > 1e5, (received, sent)  # sensors up, commands down

    est = metrics["estimates"]
    down = metrics["link"]  # the gateway's release errors; the one-way can/down latency:
    latency = json.loads((folder / "gateway.json").read_text())["down_latency"]
    print(f"\ntwo hosts over veth: omega lock error {est['omega'][0]['error_pct']:.3f} %, "
          f"tau {est['tau'][0]['error_pct']:.3f} %; lost frames {metrics['bus']['lost_frames']}"
          f"; late ticks {metrics['timing']['late_ticks']}; can/down latency p50 "
          f"{latency['p50_us']:.0f} us, p99 {latency['p99_us']:.0f} us; release error p99 "
          f"{down['all']['p99_us']:.0f} us; veth {received / 1e6:.1f} MB up, "
          f"{sent / 1e6:.2f} MB down")
