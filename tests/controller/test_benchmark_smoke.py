"""Smoke test: benchmarks/estimators.py --quick runs and prints a row for every method."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
METHODS = ("alg2+sent", "alg2 nostop", "SVF-LS", "FFT peak", "OE+sent", "xcorr", "Pade")


def test_quick_benchmark_prints_every_method() -> None:
    out = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "estimators.py"), "--quick"],
        cwd=ROOT, capture_output=True, text=True, timeout=60, check=True,
    ).stdout
    rows = [line for line in out.splitlines() if " | " in line]
    for method in METHODS:
        assert any(line.startswith(method + " ") for line in rows), method
    assert "t<1% med/max" in out and "t<0.1% med/max" in out
    assert "exact-delay fit: median" in out and "us" in out
