"""hil sweep on a local pool and on a real Dask cluster: the rows, their reuse, a failing cell,
identical tables whichever executor ran them; the command's errors and its stop."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from rig import config, scenario
from rig.cli.main import main
from rig.sweep import grid
from rig.sweep.cell import TIMING
from rig.sweep.cluster import LocalDaskCluster
from rig.sweep.engine import open_engine
from rig.sweep.sweep import Sweep, run
from rig.testing.setup import free_port
from tests.conftest import REPO

SHORT = Path(__file__).with_name("short-move.toml")
RAISING = "tests.controllers.raising:make"


def _sweep(axes: list[str] | None = None, seeds: int | None = None) -> Sweep:
    scen = scenario.load(str(SHORT))
    parsed = [grid.parse_axis(a) for a in axes] if axes else list(scen.sweep_axes)
    return Sweep(scen, config.load(), parsed, seeds or scen.sweep_seeds)


def _run(sweep: Sweep, folder: Path, workers: int = 2, scheduler: str | None = None):
    with open_engine(workers, scheduler, 30.0) as engine:
        return run(sweep, folder, engine, 0.01, lambda done, total: None, lambda: False)


def _table(folder: Path, timing: bool = False) -> list[dict[str, str]]:
    """The rows of ``folder``'s results.csv as written, the TIMING columns left out unless
    ``timing``."""
    with (folder / "results.csv").open(newline="") as fh:
        return [{k: v for k, v in row.items() if timing or k not in TIMING}
                for row in csv.DictReader(fh)]


def test_local_and_dask_cluster_give_the_same_table(tmp_path):
    sweep = _sweep()
    local = _run(sweep, tmp_path / "local")
    assert local.complete and local.ran == 6 and local.errors == 0
    rows = _table(tmp_path / "local")
    assert [r["smith.tau0_s"] for r in rows] == ["0.44", "0.44", "0.47", "0.47", "0.5", "0.5"]
    assert [r["seed"] for r in rows] == ["0", "1"] * 3
    assert rows[0]["moves.overshoot_pct_all_max"] != rows[1]["moves.overshoot_pct_all_max"], \
        "another seed, other gauge noise"
    assert all(r["passed"] in ("true", "false") and r["tau.lock_error_pct"] for r in rows)
    with LocalDaskCluster(free_port(), 2, tmp_path / "logs") as address:
        dask = _run(sweep, tmp_path / "dask", scheduler=address)
    assert dask.complete and "Dask cluster" in dask.engine and "(2 workers)" in dask.engine
    assert _table(tmp_path / "dask") == rows, "bit for bit, timing columns aside"
    workers = {r["worker"] for r in dask.rows}
    assert len(workers) == 2, "both workers ran cells"


def test_a_rerun_reuses_finished_cells_and_a_failing_cell_is_recorded(tmp_path):
    python = _sweep(["smith.tau0_s=0.44,0.5", f'controller.factory="tests.controllers.'
                     f'fixed_smith:make",{RAISING}'], seeds=1)
    python.base_cfg["controller"].update(kind="python", factory=RAISING)
    out = _run(python, tmp_path / "python")
    failed = [r for r in out.rows if r["error"]]
    assert len(failed) == 2 and out.complete
    assert all("ZeroDivisionError: the controller under test divided by zero" in r["error"]
               for r in failed)
    assert all(not r["error"] for r in out.rows if r["controller.factory"] != RAISING)
    first = _table(tmp_path / "python", timing=True)
    again = _run(python, tmp_path / "python")
    assert (again.reused, again.ran) == (2, 2), "finished cells reused, failed ones rerun"
    rerun = _table(tmp_path / "python", timing=True)
    assert [r["cell_id"] for r in rerun] == [r["cell_id"] for r in first], "same cells, in order"
    # SIL is deterministic: a finished cell run again gives the same figures, but not the same
    # worker (a new pool) nor wall time, so those tell a reused row from a recomputed one
    assert [r for r in rerun if not r["error"]] == [r for r in first if not r["error"]], \
        "a reused row is written back as it was, its worker and wall time included"
    for before, now in zip(first, rerun, strict=True):
        if before["error"]:
            assert now["error"] == before["error"], "the failed cell is recorded again"
            assert (now["worker"], now["wall_s"]) != (before["worker"], before["wall_s"]), \
                "the failed cell ran again"


def _hil(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "rig.cli.main", "sweep", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=240)


@pytest.mark.parametrize(("args", "words"), [
    (("--grid", "plant.payload=1,2"), "--grid: plant.payload"),
    (("--grid", "plant.payload_kg=-1,0.05"), "--grid: plant.payload_kg = -1: must be in"),
    (("--seeds", "0"), "--seeds: N = 0: must be in [1, 1000]"),
    (("--set", "controller.kind=external", "--grid", "moves.scale=1"),
     "an external controller needs the bus"),
    (("--grid", "moves.scale=0.5,100"), "--grid: moves.scale = 100: must be a number in [0.01, 6]"),
    (("--grid", "plant.payload_kg=0.05", "--compare", "smith.adaptiv=false"),
     "--compare: smith.adaptiv = false: unknown key"),
    (("--grid", "plant.payload_kg=0.05", "--compare", "smith.adaptive=3"),
     "--compare: smith.adaptive = 3: must be true or false"),
    (("--scheduler", "127.0.0.1:1"), "must be a Dask scheduler address"),
    (("--scheduler", "tcp://127.0.0.1:9", "--set", "sweep.scheduler_timeout_s=1"),
     "no Dask scheduler answered within 1 s"),
])
def test_bad_input_is_one_line(tmp_path, capsys, args, words):
    code = main(["sweep", str(SHORT), *args, "--out", str(tmp_path / "out")])
    lines = capsys.readouterr().err.strip().splitlines()
    assert code in (1, 2) and lines and words in lines[-1] and lines[-1].startswith("error: ")


def test_a_scenario_without_a_grid_needs_one(tmp_path, capsys):
    code = main(["sweep", "paper-nominal", "--out", str(tmp_path / "out")])
    assert code == 2 and capsys.readouterr().err.strip() == (
        "error: --grid: KEY=VALUES = (missing): scenario paper-nominal has no [sweep.grid]: "
        "give at least one --grid KEY=V1,V2,...")


def test_a_stopped_sweep_keeps_its_cells_and_writes_its_report(tmp_path):
    proc = subprocess.Popen([sys.executable, "-m", "rig.cli.main", "sweep", str(SHORT), "--grid",
                             "smith.tau0_s=0.42:0.52:30", "--workers", "1", "--out", "out"],
                            cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    results = tmp_path / "out" / "results.csv"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and (not results.exists() or
                                           len(results.read_text().splitlines()) < 3):
        time.sleep(0.2)
    os.kill(proc.pid, signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 3, err
    rows = _table(tmp_path / "out")
    assert 2 <= len(rows) < 30 and "INCOMPLETE" in out
    assert (tmp_path / "out" / "report.html").exists()
    assert (tmp_path / "out" / "map-passed.png").exists()


def test_the_scenario_s_sweep_runs_from_a_folder_outside_the_checkout(tmp_path):
    proc = _hil(str(SHORT), "--seeds", "1", "--grid", "smith.tau0_s=0.44,0.5", "--compare",
                "--workers", "2", "--out", "maps", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "compare (smith.adaptive = False): " in proc.stdout
    folder = tmp_path / "maps"
    assert len(_table(folder)) == 4
    assert {"results.csv", "sweep.json", "report.html", "map-passed.png",
            "map-moves.overshoot_pct_all_max.png"} <= {p.name for p in folder.iterdir()}
    assert REPO not in tmp_path.parents
