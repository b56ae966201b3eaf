"""The whole ``hil sim`` command, end to end (imports, simulation, evaluation, report), against
another commit's in the same benchmark run.

``python benchmarks/sim_command.py --vs REV [--runs 5] [SCENARIO]`` checks REV out in a temporary
git worktree, builds its compiled modules there (its own cache: a few minutes, once), then runs
``hil sim SCENARIO`` alternately from this checkout and from REV, each in a new process after one
warm-up run each, and prints the wall time of each side (median, min, max) and the ratio of the
medians (this checkout over REV). Alternating runs share the host's slow and fast minutes, so the
ratio is steadier than either time. A benchmark, not a test: it prints, it does not judge.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
CACHE_ENV = "FLEXHIL_COMPILED_CACHE"


def checkout(rev: str, into: Path) -> Path:
    """A detached worktree of ``rev`` in ``into`` with its compiled modules built."""
    tree = into / "tree"
    added = subprocess.run(["git", "-C", str(REPO), "worktree", "add", "-q", "--detach",
                            str(tree), rev], capture_output=True, text=True)
    if added.returncode:
        sys.exit(f"--vs {rev}: not a commit of {REPO} ({added.stderr.strip()})")
    print(f"building {rev}'s compiled modules in {tree} ...", file=sys.stderr, flush=True)
    subprocess.run([sys.executable, "-m", "protocol.compiled"], cwd=tree, env=_env(tree),
                   check=False)
    return tree


def _env(tree: Path) -> dict[str, str]:
    """The environment that makes ``python -m`` in ``tree`` run that tree's code and build."""
    return {**os.environ, "PYTHONPATH": str(tree), CACHE_ENV: str(tree / ".compiled")}


def one_run(tree: Path, scenario: str, runs: Path) -> float:
    """Wall time [s] of one ``hil sim`` from ``tree``; a failed command stops the benchmark."""
    start = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "rig.cli.main", "sim", scenario, "--runs",
                           str(runs)], cwd=tree, env=_env(tree), capture_output=True, text=True)
    took = time.perf_counter() - start
    if proc.returncode not in (0, 1):  # 1: an expectation failed, still a whole command
        sys.exit(f"hil sim in {tree} failed (exit {proc.returncode}):\n{proc.stderr[-2000:]}")
    return took


def figures(times: list[float]) -> str:
    return (f"median {statistics.median(times):6.2f} s   min {min(times):6.2f} s   "
            f"max {max(times):6.2f} s   ({len(times)} runs)")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario", nargs="?", default="paper-nominal")
    ap.add_argument("--vs", required=True, metavar="REV", help="the commit to compare with")
    ap.add_argument("--runs", type=int, default=5, help="timed runs of each side (default 5)")
    args = ap.parse_args(argv)
    if args.runs < 1:
        ap.error("--runs must be at least 1")
    with tempfile.TemporaryDirectory(prefix="sim-command-") as tmp:
        base = checkout(args.vs, Path(tmp))
        try:
            sides = {"this checkout": REPO, args.vs: base}
            times: dict[str, list[float]] = {name: [] for name in sides}
            for tree in sides.values():  # warm-up: page cache, compiled modules loaded
                one_run(tree, args.scenario, Path(tmp) / "runs")
            for i in range(args.runs):
                for name, tree in sides.items():
                    times[name].append(one_run(tree, args.scenario, Path(tmp) / "runs"))
                print(f"run {i + 1}: " + "  ".join(f"{n} {t[-1]:.2f} s" for n, t in
                                                  times.items()), file=sys.stderr, flush=True)
        finally:
            subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(base)],
                           check=False)
    print(f"hil sim {args.scenario}, end to end")
    for name, t in times.items():
        print(f"  {name:>14}: {figures(t)}")
    ratio = statistics.median(times["this checkout"]) / statistics.median(times[args.vs])
    print(f"  ratio of medians (this checkout / {args.vs}): {ratio:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
