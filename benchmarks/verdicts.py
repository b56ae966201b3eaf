"""How steady the HIL verdicts are: every bundled scenario run N times over the real bus and link.

``python benchmarks/verdicts.py [--runs 10] [--out DIR] [--set KEY=VALUE] [SCENARIO ...]`` plays
each scenario with ``hil run`` N times, interleaved (run 1 of every scenario, then run 2, ...: a
slow minute of the host hits all of them alike), and prints per scenario how many runs passed
and, per expectation, the pass count and the spread (min, median, max) of its metric. An
expectation that passes fewer than N of N is a flickering verdict: the metric or the controller
is at fault. Each run's line says how busy the host was (its steal share too): a failure on a
host that was not quiet says little.

The run folders stay in ``--out`` (default: a new folder under /tmp) and ``verdicts.json``
there is rewritten after every run, so a stopped benchmark keeps what it measured;
``--from DIR`` prints the table of an earlier benchmark's folders without running anything.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

HIL = [sys.executable, "-m", "rig.cli.main"]
SCENARIOS = ("paper-nominal", "payload-change", "delay-jump", "gauge-drift", "paper-tuning",
             "link-loss", "controller-restart")
"""The bundled scenarios with HIL verdicts (the map-* ones are sweeps, run with hil sweep)."""


def cpu_times() -> list[int]:
    """The host's CPU time counters (/proc/stat's first line: user ... steal, in jiffies)."""
    with open("/proc/stat") as stat:
        return [int(x) for x in stat.readline().split()[1:9]]


def host_share(before: list[int], after: list[int]) -> dict:
    """How the host's CPUs spent the run [%]: busy (all but idle and iowait) and steal (time the
    hypervisor gave to other guests: a run that fails while it is high did not have a quiet
    host)."""
    delta = [b - a for a, b in zip(before, after, strict=True)]
    total = sum(delta) or 1
    return {"busy_pct": 100 * (total - delta[3] - delta[4]) / total,
            "steal_pct": 100 * delta[7] / total}


def run_once(name: str, out: Path, overrides: Sequence[str] = ()) -> dict:
    """One ``hil run`` of ``name`` into ``out/name``: its exit code, metrics.json and how busy
    the host was."""
    root = out / name
    root.mkdir(parents=True, exist_ok=True)
    before = set(root.iterdir())
    start, cpu = time.monotonic(), cpu_times()
    sets = [arg for kv in overrides for arg in ("--set", kv)]
    done = subprocess.run([*HIL, "run", name, "--runs", str(root), *sets], capture_output=True,
                          text=True)
    host = host_share(cpu, cpu_times())
    made = sorted(set(root.iterdir()) - before)
    metrics = {}
    if made and (made[-1] / "metrics.json").is_file():
        metrics = json.loads((made[-1] / "metrics.json").read_text())
    return {"scenario": name, "exit": done.returncode, "wall_s": time.monotonic() - start,
            "folder": str(made[-1]) if made else None, "passed": bool(metrics.get("passed")),
            "expectations": metrics.get("expectations", []), "host": host,
            "timing": metrics.get("timing", {}),
            "reason": metrics.get("reason") or _failed(metrics)
            or (done.stderr.strip().splitlines() or [""])[-1]}


def _failed(metrics: dict) -> str:
    """The expectations a completed run failed, with their values."""
    return ", ".join(f"{x['metric']} = {x.get('value')}" for x in metrics.get("expectations", [])
                     if not x.get("ok"))


def run_line(r: dict) -> str:
    """One line per run: the verdict, and whether the loop kept up on a quiet host."""
    timing, host = r.get("timing") or {}, r["host"]
    answer = timing.get("controller_answer_p99_ms")
    return (f"{'passed' if r['passed'] else 'FAILED'} (exit {r['exit']}, {r['wall_s']:.0f} s; "
            f"host busy {host['busy_pct']:.0f} %, steal {host['steal_pct']:.1f} %; "
            f"set points on time {timing.get('set_point_on_time_pct', float('nan')):.1f} %, "
            f"controller answer p99 {float('nan') if answer is None else answer:.0f} ms)")


def from_folders(out: Path) -> list[dict]:
    """The runs of an earlier benchmark in ``out`` (its metrics.json files)."""
    runs = []
    for path in sorted(out.glob("*/*/metrics.json")):
        metrics = json.loads(path.read_text())
        runs.append({"scenario": path.parent.parent.name, "passed": bool(metrics.get("passed")),
                     "expectations": metrics.get("expectations", []),
                     "reason": metrics.get("reason") or _failed(metrics),
                     "folder": str(path.parent)})
    return runs


def table(runs: list[dict]) -> str:
    """Pass counts per scenario and per expectation, and each metric's spread."""
    lines = []
    for name in dict.fromkeys(r["scenario"] for r in runs):
        mine = [r for r in runs if r["scenario"] == name]
        lines.append(f"\n{name}: {sum(r['passed'] for r in mine)}/{len(mine)} runs passed")
        rows: dict[tuple, list] = {}
        for run in mine:
            for x in run["expectations"]:
                rows.setdefault((x["metric"], x["op"], x["bound"]), []).append(x)
        for (metric, op, bound), xs in rows.items():
            values = sorted(float(x["value"]) for x in xs if isinstance(x.get("value"),
                                                                         int | float))
            spread = (f"{values[0]:10.4g} {statistics.median(values):10.4g} {values[-1]:10.4g}"
                      if values else f"{'-':>10} {'-':>10} {'-':>10}")
            lines.append(f"  {metric:38} {op:2} {bound:<8g} "
                         f"{sum(bool(x['ok']) for x in xs):3}/{len(xs):<3} {spread}")
        for run in mine:
            if not run["passed"] and run.get("reason"):
                lines.append(f"    failed: {run['folder']}: {run['reason']}")
    head = f"  {'expectation':38} {'':2} {'bound':8} {'pass':7} {'min':>10} {'median':>10} " \
           f"{'max':>10}"
    return head + "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenarios", nargs="*", default=list(SCENARIOS))
    parser.add_argument("--runs", type=int, default=10, help="runs per scenario (default 10)")
    parser.add_argument("--out", type=Path, help="where the run folders go (default: /tmp/...)")
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="KEY=VALUE", help="a configuration override for every run "
                        "(repeatable), e.g. to compare a setting with the default")
    parser.add_argument("--from", dest="earlier", type=Path,
                        help="print the table of an earlier benchmark's --out folder")
    args = parser.parse_args()
    if args.earlier:
        print(table(from_folders(args.earlier)))
        return 0
    if args.runs < 1:
        parser.error(f"--runs {args.runs}: give at least 1")
    out = args.out or Path(tempfile.mkdtemp(prefix="flexhil-verdicts-"))
    runs: list[dict] = []
    try:
        for i in range(args.runs):
            for name in args.scenarios:
                runs.append(run_once(name, out, args.overrides))
                r = runs[-1]
                print(f"run {i + 1}/{args.runs} {name}: {run_line(r)}", flush=True)
                (out / "verdicts.json").write_text(json.dumps(runs, indent=1))
    except KeyboardInterrupt:
        print("stopped: the table of the runs so far", file=sys.stderr)
    print(table(runs))
    print(f"\nrun folders and verdicts.json: {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
