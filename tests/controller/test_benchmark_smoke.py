"""``benchmarks/estimators.py --quick`` runs and its figures show what MATH.md §3, §4 and §8 say:
estimator 2 locks ω within 0.2 % (0.5 % at 5 % gauge noise), the exact-delay fit locks τ within
1 % while Padé is biased by more than 1 %; it reports what a controller step and a fit cost, as
``benchmarks/estimator_costs.py --quick`` reports an update's and a fit's (figures only: timing is
not asserted on this shared host)."""

import re
import subprocess
import sys

from tests.conftest import REPO

ROOT = REPO
METHODS = ("alg2+sent", "alg2 nostop", "SVF-LS", "FFT peak", "OE+sent", "xcorr", "Pade")


def quick_benchmark() -> str:
    return subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "estimators.py"), "--quick"],
        cwd=ROOT, capture_output=True, text=True, timeout=120, check=True,
    ).stdout


def lock_error_pct(out: str, method: str, noise: str) -> float:
    """|median error at the lock| [%] of ``method``'s first table row at ``noise``."""
    row = next(line for line in out.splitlines()
               if re.match(rf"{re.escape(method)}\s+{noise}\s+\|", line))
    cells = [c.strip() for c in row.split("|")]
    return abs(float(cells[4].split("/")[0]))


def test_quick_benchmark_shows_the_estimators_as_the_maths_predicts() -> None:
    out = quick_benchmark()
    rows = [line for line in out.splitlines() if " | " in line]
    for method in METHODS:
        assert any(line.startswith(method + " ") for line in rows), method
    assert lock_error_pct(out, "alg2+sent", "0%") < 0.2
    assert lock_error_pct(out, "alg2+sent", "5%") < 0.5
    assert lock_error_pct(out, "OE+sent", "all") < 1.0
    assert lock_error_pct(out, "Pade", "all") > 1.0, "Padé is biased on a true dead time"
    step = re.search(r"all ticks\s+\(\s*(\d+)\): excl\. fits median\s+([\d.]+) us", out)
    fits = re.search(r"exact-delay fit: median ([\d.]+) ms, max [\d.]+ ms over (\d+) fits", out)
    assert step and int(step.group(1)) > 0 and float(step.group(2)) > 0
    assert fits and int(fits.group(2)) > 0 and float(fits.group(1)) > 0


def test_the_cost_benchmark_gives_median_p99_and_max_of_each_cost() -> None:
    out = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "estimator_costs.py"), "--quick"],
        cwd=ROOT, capture_output=True, text=True, timeout=120, check=True,
    ).stdout
    found = re.findall(r"^(.+?):\s+median ([\d.]+), p99 ([\d.]+), max ([\d.]+) (us|ms) over "
                       r"(\d+)", out, re.MULTILINE)
    assert [f[0] for f in found] == ["estimator-2 update, each call",
                                     "estimator-2 update, batch mean", "exact-delay fit"], out
    for _, median, p99, top, _, count in found:
        assert int(count) > 0 and 0 < float(median) <= float(p99) <= float(top), out
