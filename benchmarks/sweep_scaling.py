"""Benchmark of ``hil sweep`` engines on one grid: cells per second on a local pool of 1 and 2
worker processes and on a 2-worker Dask distributed cluster (a real ``dask scheduler`` and two
``dask worker`` processes on this host), with the scaling ratios, and the SIL real-time factor
of the cells (per worker).

Run: ``.venv/bin/python benchmarks/sweep_scaling.py [--cells N] [--scenario NAME]`` (a benchmark,
not a test: prints a table, no pass/fail). The tables of the three runs are compared: equal bit
for bit, timing columns aside, or the benchmark says where they differ.
"""

from __future__ import annotations

import argparse
import csv
import statistics
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from rig import config, scenario  # noqa: E402
from rig.sweep import grid  # noqa: E402
from rig.sweep.cell import TIMING  # noqa: E402
from rig.sweep.cluster import LocalDaskCluster  # noqa: E402
from rig.sweep.engine import open_engine  # noqa: E402
from rig.sweep.sweep import Sweep, run  # noqa: E402
from rig.testing.setup import free_port  # noqa: E402


def _sweep(name: str, cells: int) -> Sweep:
    scen = scenario.load(name)
    axis = grid.parse_axis(f"smith.tau0_s=0.44:0.50:{cells}")
    return Sweep(scen, config.load(), [axis])


def _timed(sweep: Sweep, folder: Path, workers: int | None, scheduler: str | None):
    with open_engine(workers, scheduler, 30.0) as engine:
        run(sweep, folder, engine, 0.01, lambda done, total: None, lambda: False, fresh=True)
        # the pool is warm now (its processes have imported the numerics): time a second run
        return run(sweep, folder, engine, 0.01, lambda done, total: None, lambda: False,
                   fresh=True)


def _table(folder: Path) -> list[dict[str, str]]:
    with (folder / "results.csv").open(newline="") as fh:
        return [{k: v for k, v in r.items() if k not in TIMING} for r in csv.DictReader(fh)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cells", type=int, default=12)
    ap.add_argument("--scenario", default="paper-nominal")
    args = ap.parse_args()
    sweep = _sweep(args.scenario, args.cells)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        results = {"local, 1 worker": _timed(sweep, root / "l1", 1, None),
                   "local, 2 workers": _timed(sweep, root / "l2", 2, None)}
        with LocalDaskCluster(free_port(), 2, root / "logs") as address:
            results["Dask cluster, 2 workers"] = _timed(sweep, root / "dask", None, address)
        same = _table(root / "l1") == _table(root / "l2") == _table(root / "dask")
    base = results["local, 1 worker"]
    rate0 = base.ran / base.wall_s
    print(f"{args.cells} cells of {args.scenario} ({sweep.scenario.duration_s:g} s each), "
          "second run on a warm engine")
    print(f"{'engine':26s} {'cells/s':>8s} {'ratio':>6s} {'RTF median':>10s} {'RTF min':>8s}")
    for label, out in results.items():
        rate = out.ran / out.wall_s
        rtf = [r["realtime_factor"] for r in out.rows if r.get("realtime_factor")]
        print(f"{label:26s} {rate:8.2f} {rate / rate0:6.2f} {statistics.median(rtf):10.1f} "
              f"{min(rtf):8.1f}")
    print("tables identical (timing columns aside):", "yes" if same else "NO")


if __name__ == "__main__":
    main()
