"""``hil bench flood``: a live emulator flooded with fuzzed frames (rig.bench.fuzz).

Two runs of the emulator process on its own udp_multicast port, each with a controller-like
peer answering every SYNC with an enabled DRIVE_CMD at 0 rad: a quiet one (the baseline), and
one where ``--frames`` fuzzed frames (``--valid-share`` of them DRIVE_CMDs with valid E2E and a
random set point) come at ``--rate`` frames/s. Printed: the emulator's counts per class, the
drive's faults, its tick lateness in both runs (and their ratio), and the largest motor
excursion, which the safety envelope bounds (DESIGN §3).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from controller.commander import DriveCommander
from emulator.node import OWN_IDS
from protocol.bus import open_bus
from protocol.frames import TICK_STAMP_MODULO, FrameChecker, FrameEncoder, message
from rig import config
from rig.bench.fuzz import Fuzzer
from rig.records import tickcsv

SYNC_ID, STATUS_ID = message("SYNC").frame_id, message("DRIVE_STATUS").frame_id
SETTLE_S = 1.0  # before the flood and after it, inside the emulator's run


def run_flood_bench(args: argparse.Namespace) -> int:
    cfg = config.load(args.config, args.overrides)
    bus_cfg = {**cfg["bus"], "interface": "udp_multicast", "port": cfg["bus"]["port"] + 200}
    flood_s = args.frames / args.rate
    runs = {}
    for name, frames in (("quiet", 0), ("flood", args.frames)):
        print(f"bench flood: {name} run (~{flood_s + 2 * SETTLE_S:.0f} s)", flush=True)
        runs[name] = _one_run(args, bus_cfg, frames, flood_s)
    _print(runs, cfg, args)
    return 0


def _one_run(args: argparse.Namespace, bus_cfg: dict[str, Any], frames: int,
             flood_s: float) -> dict[str, Any]:
    with tempfile.TemporaryDirectory() as tmp:
        summary, trace = Path(tmp) / "emulator.json", Path(tmp) / "truth.csv"
        cmd = [sys.executable, "-m", "rig.cli.main", "emulator",
               "--config", str(config.locate(args.config)),
               *sum((["--set", o] for o in args.overrides), []), "--set",
               f"bus.port={bus_cfg['port']}", "--quiet", "--summary", str(summary),
               "--trace", str(trace)]
        proc = subprocess.Popen(cmd)
        bus = open_bus(bus_cfg)
        try:
            peer = _Peer(bus)
            peer.start()
            if not peer.first_sync.wait(30):
                raise SystemExit("bench flood: the emulator sent no SYNC within 30 s")
            time.sleep(SETTLE_S)
            fuzzer = Fuzzer(seed=args.seed, valid_share=args.valid_share)
            drops_before = udp_receive_buffer_errors()
            start = time.monotonic()
            sent = _flood(bus, fuzzer, peer, frames, args.rate) if frames else {}
            time.sleep(max(0.0, flood_s - (time.monotonic() - start)))
            sent["flood_s"] = time.monotonic() - start
            time.sleep(SETTLE_S)
            proc.terminate()  # the emulator writes its summary and trace as it stops
            proc.wait(30)
            drops_after = udp_receive_buffer_errors()
            if drops_before is not None and drops_after is not None:
                sent["socket_drops"] = drops_after - drops_before
            peer.stop()
        finally:
            if proc.poll() is None:
                proc.terminate()
                proc.wait(30)
            bus.shutdown()
        return {"summary": json.loads(summary.read_text()), "truth": tickcsv.read(trace),
                "made": dict(fuzzer.made), "sent": sent, "sent_by_peer": peer.sent}


class _Peer(threading.Thread):
    """Answers every SYNC with a DRIVE_CMD at 0 rad stamped with its tick, enabling the drive
    and resetting its faults as the controller does (controller.commander.DriveCommander): a
    controller holding the arm; ``tick`` is the newest SYNC heard."""

    def __init__(self, bus: Any) -> None:
        super().__init__(daemon=True)
        self.bus, self.tick, self.sent, self.first_sync = bus, 0, 0, threading.Event()
        self._stopping = threading.Event()
        self.frames, self.commander = FrameEncoder(), DriveCommander()

    def stop(self) -> None:
        self._stopping.set()
        self.join(5)

    def run(self) -> None:
        checker = FrameChecker()
        while not self._stopping.is_set():
            frame = self.bus.recv(0.1)
            if frame is None or frame.arbitration_id not in (STATUS_ID, SYNC_ID):
                continue
            heard = checker.check(frame)
            if not heard.accepted:
                continue
            if heard.name == "DRIVE_STATUS":
                self.commander.on_status(int(heard.signals["State"]))
                continue
            self.tick = int(heard.signals["Tick"])
            self.first_sync.set()
            enable, reset = self.commander.bits()
            self.sent += 1
            self.bus.send(self.frames.encode("DRIVE_CMD", ThetaMRef=0.0, Enable=int(enable),
                                             FaultReset=int(reset),
                                             SyncTick=self.tick % TICK_STAMP_MODULO))


def _flood(bus: Any, fuzzer: Fuzzer, peer: _Peer, frames: int, rate: float) -> dict[str, int]:
    """Send ``frames`` fuzzed frames at ``rate`` [frames/s] (in bursts of 1 ms); how many, and
    how many of them carry an id of the emulator's own frames (which it skips as echoes)."""
    start, sent, own = time.perf_counter(), 0, 0
    while sent < frames:
        due = min(frames, int((time.perf_counter() - start) * rate) + 1)
        while sent < due:
            frame = fuzzer.frame(peer.tick)[1]
            bus.send(frame)
            sent += 1
            own += frame.arbitration_id in OWN_IDS
        time.sleep(0.001)
    return {"sent": sent, "own_ids": own}


def udp_receive_buffer_errors() -> int | None:
    """The host's count of UDP datagrams dropped for a full socket receive buffer (Linux)."""
    try:
        rows = [line.split() for line in Path("/proc/net/snmp").read_text().splitlines()
                if line.startswith("Udp:")]
        return int(dict(zip(rows[0], rows[1], strict=True))["RcvbufErrors"])
    except (OSError, KeyError, IndexError, ValueError):
        return None


def _lateness(summary: dict[str, Any]) -> dict[str, float]:
    late = summary.get("lateness", {})
    return {k: late.get(k, float("nan")) for k in ("p50_us", "p99_us", "max_us", "late_ticks")}


def _print(runs: dict[str, dict[str, Any]], cfg: dict[str, Any], args: argparse.Namespace) -> None:
    from rich.console import Console
    from rich.table import Table

    flood = runs["flood"]
    received = Counter(flood["summary"]["received"])
    sent = flood["sent"]
    table = Table(title=f"{sent['sent']} fuzzed frames in {sent['flood_s']:.1f} s "
                        f"({sent['sent'] / sent['flood_s']:.0f}/s) "
                        f"({args.valid_share * 100:.1f} % valid E2E DRIVE_CMDs)")
    table.add_column("emulator's verdict")
    table.add_column("frames", justify="right")
    for verdict, n in sorted(received.items()):
        table.add_row(verdict, str(n))
    table.add_row("too_early (due beyond the playout lead)", str(flood["summary"]["too_early"]))
    Console().print(table)
    print("frames made by kind:", json.dumps(flood["made"]))
    counted = sum(received.values()) - received["implausible"]
    expected = sent["sent"] - sent["own_ids"] + flood["sent_by_peer"]
    print(f"frames the emulator counted: {counted} of the {expected} it should hear "
          f"({sent['sent']} fuzzed, {sent['own_ids']} of them with its own ids, which it skips, "
          f"+ {flood['sent_by_peer']} of the holding controller); datagrams the host dropped "
          f"for a full socket buffer meanwhile (every receiver on the port, this one's too): "
          f"{sent.get('socket_drops', 'unknown')}")
    timing = Table(title="emulator tick lateness [µs]")
    for col in ("run", "p50", "p99", "max", "late ticks"):
        timing.add_column(col, justify="right")
    for name, run in runs.items():
        late = _lateness(run["summary"])
        timing.add_row(name, *(f"{late[k]:.0f}" for k in ("p50_us", "p99_us", "max_us")),
                       str(late["late_ticks"]))
    quiet, loud = _lateness(runs["quiet"]["summary"]), _lateness(flood["summary"])
    Console().print(timing)
    print(f"flood / quiet: p99 x{loud['p99_us'] / max(quiet['p99_us'], 1e-9):.2f}, "
          f"max x{loud['max_us'] / max(quiet['max_us'], 1e-9):.2f}")
    truth = flood["truth"]
    faults = Counter(int(c) for c in np.unique(truth["fault_code"]) if c)
    print(f"largest motor excursion: {np.max(np.abs(truth['theta_m_rad'])):.4f} rad "
          f"(set point applied: {np.max(np.abs(truth['theta_m_ref_applied_rad'])):.4f} rad; "
          f"travel ±{cfg['drive']['travel_rad']} rad); ticks faulted: "
          f"{int(np.sum(truth['drive_state'] == 2))} of {len(truth['tick'])}, fault codes seen "
          f"{sorted(faults)}")
