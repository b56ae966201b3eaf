"""Benchmark of the operator link at the rig rate: latency, delay-emulation error, Zenoh overhead.

Run: ``.venv/bin/python benchmarks/link.py [--duration S] [--delay S]`` (a benchmark, not a test;
prints a table, no pass/fail). Every case streams DRIVE_CMD-like frames at 500 Hz for
``--duration`` seconds from this process and times each frame from just before ``send()`` to
the return of ``recv()`` in the receiving thread (wall clock; what a consuming node sees):

* local bus: udp_multicast -> udp_multicast on one port (the baseline a rig-site node sees);
* zenoh interface: ``can.Bus(interface="zenoh")`` console side -> rig side, no gateway;
* gateway forward, delay 0: zenoh interface -> ``hil gateway`` -> rig bus (one-way latency);
* gateway forward, delay D: the same with ``link.forward_delay_s = D``; the row shows the
  delay-emulation error (measured delay - D), and the gateway's own release error
  (release - due, from its ``--summary``) follows as a separate row;
* gateway return, delay 0: rig bus -> ``hil gateway`` -> zenoh interface.

The zenoh extra latency is "gateway forward, delay 0" minus "local bus" (p50). A host-stall probe
(a process sleeping 1 ms at a time, memory locked) runs alongside; its lateness shows how much
of each tail is the host stalling every process at once rather than the link.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import can
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from protocol.frames import FrameEncoder  # noqa: E402

RATE_HZ = 500
CHANNEL = "239.74.163.2"
PROBE = """
import signal, sys, time
sys.path.insert(0, {repo!r})
from rig.process import tune_for_realtime
tune_for_realtime(0)
late = []
signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
try:
    while True:
        t = time.perf_counter(); time.sleep(0.001); late.append(time.perf_counter() - t - 0.001)
finally:
    print(" ".join(f"{x:.6f}" for x in late), flush=True)
"""


def stats_us(x: np.ndarray) -> tuple[float, float, float]:
    us = np.asarray(x) * 1e6
    return float(np.percentile(us, 50)), float(np.percentile(us, 99)), float(us.max())


def stream(send: can.BusABC, recv: can.BusABC, seconds: float) -> tuple[np.ndarray, int]:
    """Send frames at RATE_HZ on ``send``; returns (receive - send times [s], frames lost)."""
    n = int(seconds * RATE_HZ)
    if n > 65536:
        raise SystemExit("error: --duration: at most 131 s (frames are numbered in 16 bits)")
    sent, got = np.full(n, np.nan), np.full(n, np.nan)
    done = threading.Event()

    def receiver() -> None:
        while not done.is_set():
            frame = recv.recv(0.1)
            now = time.time()
            if frame is not None and frame.arbitration_id == 0x101:
                i = int.from_bytes(frame.data[6:8], "little")
                if i < n and np.isnan(got[i]):
                    got[i] = now

    thread = threading.Thread(target=receiver, daemon=True)
    thread.start()
    encoder = FrameEncoder()
    t0 = time.perf_counter()
    for i in range(n):
        frame = encoder.encode("DRIVE_CMD", ThetaMRef=0.0, SyncTick=i)
        remaining = t0 + i / RATE_HZ - time.perf_counter()
        if remaining > 0:
            time.sleep(remaining)
        sent[i] = time.time()
        send.send(frame)
    time.sleep(1.5)
    done.set()
    thread.join(2)
    ok = ~np.isnan(got)
    return got[ok] - sent[ok], int(n - ok.sum())


def stream_then_close(send: can.BusABC, recv: can.BusABC, seconds: float
                      ) -> tuple[np.ndarray, int]:
    """:func:`stream` between two buses opened for it; both are shut down afterwards."""
    try:
        return stream(send, recv, seconds)
    finally:
        send.shutdown()
        recv.shutdown()


def udp(port: int) -> can.BusABC:
    return can.Bus(interface="udp_multicast", channel=CHANNEL, port=port, fd=False)


def zenoh_bus(endpoint: str, side: str = "console") -> can.BusABC:
    return can.Bus(interface="zenoh", channel="hil/bench", endpoint=endpoint, side=side,
                   connect_timeout_s=30.0)


def start_gateway(port: int, endpoint: str, forward_s: float, summary: Path) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "rig.cli.main", "gateway", "--quiet", "--summary", str(summary),
           "--set", f"bus.port={port}", "--set", f"link.endpoint={endpoint}",
           "--set", "rig.name=bench", "--set", f"link.forward_delay_s={forward_s}"]
    return subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL)


def wait_linked(console: can.BusABC, timeout_s: float = 20.0) -> None:
    """Until the gateway's heartbeat comes back through can/up."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        frame = console.recv(0.2)
        if frame is not None and frame.arbitration_id == 0x703:
            return
    raise SystemExit("error: no gateway heartbeat through the link within 20 s")


def gateway_case(port: int, endpoint: str, forward_s: float, seconds: float,
                 direction: str) -> tuple[np.ndarray, int, dict]:
    with tempfile.TemporaryDirectory() as tmp:
        summary = Path(tmp) / "gateway.json"
        proc = start_gateway(port, endpoint, forward_s, summary)
        rig, console = udp(port), None
        try:
            console = zenoh_bus(endpoint)
            wait_linked(console)
            if direction == "forward":
                delays, lost = stream(console, rig, seconds)
            else:
                delays, lost = stream(rig, console, seconds)
        finally:
            if console is not None:
                console.shutdown()
            rig.shutdown()
            proc.terminate()
            proc.wait(30)
        return delays, lost, json.loads(summary.read_text())


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=10.0, metavar="S",
                        help="seconds of streaming per case (default 10)")
    parser.add_argument("--delay", type=float, default=0.46, metavar="S",
                        help="forward delay of the delay-emulation case (default 0.46)")
    args = parser.parse_args()
    base = 44000 + os.getpid() % 500 * 4
    endpoint = f"tcp/127.0.0.1:{base - 20000}"
    probe = subprocess.Popen([sys.executable, "-c", PROBE.replace("{repo!r}", repr(str(REPO)))],
                             stdout=subprocess.PIPE, text=True)
    t_start = time.monotonic()
    rows: list[tuple[str, np.ndarray, int, float]] = []
    print(f"streaming {RATE_HZ} frames/s for {args.duration:g} s per case ...", flush=True)

    delays, lost = stream_then_close(udp(base), udp(base), args.duration)
    rows.append(("local bus (udp_multicast)", delays, lost, 0.0))

    rig = zenoh_bus(f"tcp/127.0.0.1:{base - 20000 + 1}", side="rig")
    delays, lost = stream_then_close(zenoh_bus(f"tcp/127.0.0.1:{base - 20000 + 1}"), rig,
                                     args.duration)
    rows.append(("zenoh interface, no gateway", delays, lost, 0.0))

    delays, lost, _ = gateway_case(base + 1, endpoint, 0.0, args.duration, "forward")
    rows.append(("gateway forward, delay 0", delays, lost, 0.0))
    delays, lost, summary = gateway_case(base + 2, endpoint, args.delay, args.duration, "forward")
    rows.append((f"gateway forward, delay {args.delay:g} s: error", delays, lost, args.delay))
    release = summary["release_error"]["forward"]
    delays, lost, _ = gateway_case(base + 3, endpoint, 0.0, args.duration, "return")
    rows.append(("gateway return, delay 0", delays, lost, 0.0))

    probe.terminate()
    out, _ = probe.communicate(timeout=30)
    stalls = np.array([float(x) for x in out.split()]) if out.strip() else np.zeros(1)

    print(f"\n{'case':44s} {'frames':>7s} {'lost':>5s} {'p50 us':>9s} {'p99 us':>9s} "
          f"{'max us':>9s}")
    for name, delays, lost, offset in rows:
        p50, p99, worst = stats_us(delays - offset)
        print(f"{name:44s} {delays.size:7d} {lost:5d} {p50:9.0f} {p99:9.0f} {worst:9.0f}")
    print(f"{'gateway release error (release - due)':44s} {release['n']:7d} {'':5s} "
          f"{release['p50_us']:9.0f} {release['p99_us']:9.0f} {release['max_us']:9.0f}")
    p50, p99, worst = stats_us(stalls)
    print(f"{'host probe: 1 ms sleep overshoot':44s} {stalls.size:7d} {'':5s} {p50:9.0f} "
          f"{p99:9.0f} {worst:9.0f}")
    local, gw = np.percentile(rows[0][1], 50), np.percentile(rows[2][1], 50)
    print(f"\nzenoh link extra one-way latency over the local bus (p50): "
          f"{(gw - local) * 1e6:.0f} us"
          f"; host stalls > 10 ms: {(stalls > 0.01).sum()} in "
          f"{time.monotonic() - t_start:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
