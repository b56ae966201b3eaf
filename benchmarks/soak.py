"""Soak: a long HIL run of paper-nominal's moves over the bus and the link (default 10 min).

The scenario is paper-nominal's (its configuration and expectations) with its moves repeated
every ``--period`` seconds for ``--minutes``; ``hil run`` runs it as usual. Meanwhile the RSS of
every process of the run (hil run, gateway, emulator, controller and its fit worker, console) is
sampled, and an independent listener counts the frames on the rig bus. Printed: RSS per process
at start and end, frames heard against frames in bus.log, and every lock's error against the
scenario's bounds.

    python benchmarks/soak.py [--minutes 10] [--port 46000]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import threading
import time
import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from protocol.bus import open_bus  # noqa: E402
from rig import config  # noqa: E402
from rig.records import buslog  # noqa: E402

SAMPLE_S = 5.0
START_S = 20.0  # RSS "at start": once every process has come up and the first move is done


def scenario_text(minutes: float, period_s: float) -> str:
    """paper-nominal with its move pair repeated every ``period_s`` for ``minutes``."""
    base = tomllib.loads((REPO / "scenarios" / "paper-nominal.toml").read_text())
    duration = minutes * 60.0
    lines = ["[scenario]", 'name = "soak"',
             f'description = "paper-nominal moves every {period_s:g} s for {minutes:g} min"',
             f"duration_s = {duration}", "", "[config]"]
    lines += [f'"{k}" = {v!r}' for k, v in base["config"].items()]
    at, to = 1.0, 0.5
    while at + period_s <= duration:
        lines += ["", "[[moves]]", f"at_s = {at}", f"to_rad = {to}", "duration_s = 0.4"]
        at, to = at + period_s, 0.5 - to
    for expect in base["expect"]:
        lines += ["", "[[expect]]"] + [f"{k} = {v!r}".replace("'", '"') for k, v in expect.items()]
    return "\n".join(lines) + "\n"


def descendants(pid: int) -> dict[int, str]:
    """pid -> role of every process below ``pid`` (from their command lines)."""
    out: dict[int, str] = {}
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            stat = (proc / "stat").read_text().rsplit(")", 1)[1].split()
            cmd = (proc / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        out[int(proc.name)] = (int(stat[1]), _role(cmd))
    tree, frontier = {}, {pid}
    while frontier:
        kids = {p for p, (ppid, _) in out.items() if ppid in frontier}
        tree.update({p: out[p][1] for p in kids})
        frontier = kids
    return tree


def _role(cmd: list[bytes]) -> str:
    words = [w.decode(errors="replace") for w in cmd if w]
    for role in ("gateway", "emulator", "controller", "console"):
        if role in words:
            return role
    if any("multiprocessing" in w for w in words):
        return "fit worker" if any("spawn_main" in w for w in words) else "resource tracker"
    return " ".join(words[:3])


def rss_mib(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        return None
    return None


class BusCounter(threading.Thread):
    """Counts every frame heard on the rig bus (its own receiver)."""

    def __init__(self, bus_cfg: dict) -> None:
        super().__init__(daemon=True)
        self.bus, self.stamps = open_bus(bus_cfg), []
        self._stopping = threading.Event()

    def run(self) -> None:
        while not self._stopping.is_set():
            frame = self.bus.recv(0.1)
            if frame is not None:
                self.stamps.append(frame.timestamp)

    def stop(self) -> None:
        self._stopping.set()
        self.join(5)
        self.bus.shutdown()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--period", type=float, default=11.0, help="s between moves")
    ap.add_argument("--port", type=int, default=46000, help="rig bus port (link: port - 20000)")
    ap.add_argument("--out", default="runs/soak", help="where the work folder goes")
    args = ap.parse_args()
    work = Path(args.out).resolve()
    (work / "scenarios").mkdir(parents=True, exist_ok=True)
    (work / "scenarios" / "soak.toml").write_text(scenario_text(args.minutes, args.period))
    sets = ["--set", f"bus.port={args.port}", "--set",
            f"link.endpoint=tcp/127.0.0.1:{args.port - 20000}"]
    cfg = config.load(REPO / "hil.toml", [sets[1], sets[3]])
    counter = BusCounter(cfg["bus"])
    counter.start()
    cmd = [sys.executable, "-m", "rig.cli.main", "run", "soak", "--config",
           str(REPO / "hil.toml"), "--runs", str(work / "runs"), *sets]
    started = time.monotonic()
    proc = subprocess.Popen(cmd, cwd=work, stdout=subprocess.DEVNULL)
    samples: dict[tuple[int, str], list[tuple[float, float]]] = {}
    playing_until = 0.0  # the last sample while the console played (before the evaluation)
    while proc.poll() is None:
        t = time.monotonic() - started
        below = {proc.pid: "hil run", **descendants(proc.pid)}
        if "console" in below.values():
            playing_until = t
        for pid, role in below.items():
            rss = rss_mib(pid)
            if rss is not None:
                samples.setdefault((pid, role), []).append((t, rss))
        time.sleep(SAMPLE_S)
    counter.stop()
    folder = sorted((work / "runs").glob("soak-*"))[-1]
    _report(proc.returncode, folder, samples, playing_until, counter.stamps, args)
    return 0


def _report(code: int, folder: Path, samples: dict, playing_until: float, stamps: list[float],
            args: argparse.Namespace) -> None:
    metrics = json.loads((folder / "metrics.json").read_text())
    print(f"soak: {args.minutes:g} min, hil run exit {code}, passed {metrics['passed']}, "
          f"folder {folder}")
    print(f"RSS [MiB] at {START_S:g} s, half-way and at the scenario's end ({playing_until:.0f} s)")
    print(f"{'process':<18}{'pid':>8}{'start':>9}{'half':>9}{'end':>9}{'growth':>9}")
    for (pid, role), rows in sorted(samples.items(), key=lambda kv: kv[0][1]):
        played = [(t, r) for t, r in rows if START_S <= t <= playing_until] or rows
        start, half, end = played[0][1], played[len(played) // 2][1], played[-1][1]
        print(f"{role:<18}{pid:>8}{start:>9.1f}{half:>9.1f}{end:>9.1f}"
              f"{(end / start - 1) * 100:>8.1f}%")
    run = json.loads((folder / "run.json").read_text())
    t0, t1 = run["t0_wall_s"], run["t0_wall_s"] + metrics["duration_s"]
    heard = sum(t0 <= s <= t1 for s in stamps)
    logged = buslog.count_frames(folder / "bus.log", t0, t1)
    print(f"frames on the rig bus during the scenario: heard {heard}, in bus.log {logged} "
          f"(difference {logged - heard})")
    bounds = {e["metric"]: e["bound"] for e in metrics["expectations"]}
    for name, locks in metrics["estimates"].items():
        errors = [abs(lock["error_pct"]) for lock in locks if lock.get("error_pct") is not None]
        bound = bounds.get(f"{name}.lock_error_pct")
        if errors:
            print(f"{name} locks: {len(errors)}, |error| max {max(errors):.3f} % "
                  f"(bound {bound}), all within: {bound is None or max(errors) <= bound}")


if __name__ == "__main__":
    sys.exit(main())
