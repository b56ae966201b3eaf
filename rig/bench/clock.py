"""``hil bench clock``: the emulator's rig clock against python-can's ``send_periodic``.

Both run at 2 ms for the same time in the same run, each in its own process on its own
udp_multicast port, while a controller-like peer (answers every SYNC with a DRIVE_CMD after
``--work-us`` of computation) and a gateway-like peer (forwards every frame to another port) keep
the machine as busy as a full run would. Lateness is measured two ways: by the rig clock itself
when SYNC has been sent, and at a receiver from kernel receive timestamps against the ideal 2 ms
grid (both sources measured the same way, so the figures compare).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import can
import numpy as np

from emulator.clock import lateness_stats
from protocol.bus import open_bus
from protocol.frames import FrameEncoder, message
from protocol.timing import TS_S
from rig import config
from rig.process import tune_for_realtime

SYNC_ID = message("SYNC").frame_id
PERIODIC_ID = 0x7F0


def run_clock_bench(args: argparse.Namespace) -> int:
    cfg = config.load(args.config, args.overrides)
    base = cfg["bus"]["port"] + 100
    ports = {"rig": base, "periodic": base + 1, "forward": base + 2}
    late_s = cfg["timing"]["late_threshold_s"]
    with tempfile.TemporaryDirectory() as tmp:
        summary = Path(tmp) / "emulator.json"
        procs = _start_processes(args, ports, summary)
        try:
            grids = _receive(cfg["bus"], ports, args.duration + 2.0)
        finally:
            for proc in procs:
                proc.terminate()
            for proc in procs:
                proc.wait(30)
        own = json.loads(summary.read_text())["lateness"] if summary.exists() else None
    _print_table(own, grids, late_s, args)
    return 0


def _start_processes(args: argparse.Namespace, ports: dict[str, int], summary: Path) -> list:
    py = [sys.executable, "-m"]
    common = ["--config", str(config.locate(args.config)),
              *sum((["--set", o] for o in args.overrides), [])]
    emulator = [*py, "rig.cli.main", "emulator", *common, "--quiet", "--duration",
                str(args.duration + 1.0), "--summary", str(summary),
                "--set", f"bus.port={ports['rig']}"]
    me = [*py, "rig.bench.clock"]
    return [
        subprocess.Popen(emulator),
        subprocess.Popen([*me, "periodic", str(ports["periodic"]), str(args.duration + 1.0)]),
        subprocess.Popen([*me, "controller", str(ports["rig"]), str(args.work_us)]),
        subprocess.Popen([*me, "gateway", str(ports["rig"]), str(ports["forward"])]),
    ]


def _receive(bus_cfg: dict, ports: dict[str, int], seconds: float) -> dict[str, np.ndarray]:
    """(index, kernel timestamp) pairs of SYNC and of the periodic frame, received in threads."""
    got: dict[str, list[tuple[int, float]]] = {"rig": [], "periodic": []}

    def listen(name: str, frame_id: int, offset: int) -> None:
        bus = open_bus({**bus_cfg, "interface": "udp_multicast", "port": ports[name]})
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            frame = bus.recv(0.1)
            if frame is not None and frame.arbitration_id == frame_id:
                got[name].append((int.from_bytes(frame.data[offset:offset + 4], "little"),
                                  frame.timestamp))
        bus.shutdown()

    threads = [threading.Thread(target=listen, args=("rig", SYNC_ID, 2)),
               threading.Thread(target=listen, args=("periodic", PERIODIC_ID, 0))]
    for t in threads:
        t.start()
    for k in range(int(seconds // 10)):
        time.sleep(10)
        print(f"bench clock: {10 * (k + 1)} s of {seconds:.0f} s", flush=True)
    for t in threads:
        t.join()
    return {name: np.array(rows, dtype=float).reshape(-1, 2) for name, rows in got.items()}


def grid_lateness(rows: np.ndarray) -> tuple[np.ndarray, int]:
    """Lateness [s] of each (index, time) against the best-fitting 2 ms grid, and lost frames."""
    if len(rows) < 2:
        return np.zeros(0), 0
    index, stamp = rows[:, 0] - rows[0, 0], rows[:, 1]
    offset = stamp - index * TS_S
    lost = int(index[-1] + 1 - len(np.unique(index)))
    return offset - offset.min(), lost


def _print_table(own: dict | None, grids: dict[str, np.ndarray], late_s: float, args) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"2 ms clocks over {args.duration:.0f} s, controller-like load "
                        f"{args.work_us} µs/tick + gateway-like forwarder")
    for col in ("source", "measured at", "ticks", "p50 µs", "p99 µs", "max µs",
                f"late (> {late_s * 1e6:.0f} µs)", "lost"):
        table.add_column(col, justify="right")
    if own:
        table.add_row("rig clock", "sender", str(own["ticks"]), f"{own['p50_us']:.0f}",
                      f"{own['p99_us']:.0f}", f"{own['max_us']:.0f}", str(own["late_ticks"]), "-")
    for name, label in (("rig", "rig clock"), ("periodic", "python-can send_periodic")):
        late, lost = grid_lateness(grids[name])
        s = lateness_stats(late, late_s)
        table.add_row(label, "receiver", str(s.ticks), f"{s.p50_us:.0f}", f"{s.p99_us:.0f}",
                      f"{s.max_us:.0f}", str(s.late_ticks), str(lost))
    Console().print(table)
    print("target: p99 <= 100 µs, max <= 1 ms, no lost tick")


# -- child processes ---------------------------------------------------------------------------

def _periodic(port: int, seconds: float) -> None:
    """python-can's own periodic sender at 2 ms, a 32-bit counter in the data."""
    tune_for_realtime()
    bus = can.Bus(interface="udp_multicast", channel="239.74.163.2", port=port, fd=False)
    msg = can.Message(arbitration_id=PERIODIC_ID, data=bytes(8), is_extended_id=False)
    count = [0]

    def bump(m: can.Message) -> None:
        m.data[0:4] = count[0].to_bytes(4, "little")
        count[0] += 1

    task = bus.send_periodic(msg, TS_S, modifier_callback=bump)
    time.sleep(seconds)
    task.stop()
    bus.shutdown()


def _controller_like(port: int, work_us: float) -> None:
    """Answers every SYNC with a DRIVE_CMD after ``work_us`` of busy computation."""
    bus = can.Bus(interface="udp_multicast", channel="239.74.163.2", port=port, fd=False)
    enc = FrameEncoder()
    while True:
        frame = bus.recv(1.0)
        if frame is None or frame.arbitration_id != SYNC_ID:
            continue
        end = time.perf_counter() + work_us * 1e-6
        x = 0.0
        while time.perf_counter() < end:
            x += 1.0
        bus.send(enc.encode("DRIVE_CMD", ThetaMRef=0.0, Enable=0))


def _gateway_like(port: int, forward_port: int) -> None:
    """Forwards every frame heard on ``port`` to ``forward_port``."""
    src = can.Bus(interface="udp_multicast", channel="239.74.163.2", port=port, fd=False)
    dst = can.Bus(interface="udp_multicast", channel="239.74.163.2", port=forward_port, fd=False)
    while True:
        frame = src.recv(1.0)
        if frame is not None:
            dst.send(frame)


if __name__ == "__main__":
    role, *rest = sys.argv[1:]
    try:
        if role == "periodic":
            _periodic(int(rest[0]), float(rest[1]))
        elif role == "controller":
            _controller_like(int(rest[0]), float(rest[1]))
        elif role == "gateway":
            _gateway_like(int(rest[0]), int(rest[1]))
    except KeyboardInterrupt:
        pass
