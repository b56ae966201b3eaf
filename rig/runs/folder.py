"""Run folders ``runs/<scenario>-<timestamp>/``: trace CSV, metrics.json, plots, report.html."""

from __future__ import annotations

import csv
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

RUNS = Path("runs")


def new_folder(scenario: str, mode: str, root: Path = RUNS) -> Path:
    """A fresh folder: ``<scenario>-<stamp>`` for HIL, ``<scenario>-sil-<stamp>`` for SIL."""
    stamp = time.strftime("%Y%m%d-%H%M%S")
    name = f"{scenario}-{stamp}" if mode == "hil" else f"{scenario}-{mode}-{stamp}"
    folder = root / name
    n = 1
    while folder.exists():
        folder = root / f"{name}-{n}"
        n += 1
    folder.mkdir(parents=True)
    return folder


def write_trace(path: Path, trace: dict[str, np.ndarray]) -> Path:
    """One row per tick, columns in the trace's order."""
    names = list(trace)
    data = np.column_stack([trace[n] for n in names])
    with path.open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(names)
        for row in data:
            writer.writerow([f"{v:.9g}" for v in row])
    return path


def write_metrics(path: Path, metrics: dict[str, Any]) -> Path:
    path.write_text(json.dumps(_clean(metrics), indent=1))
    return path


def _clean(obj: Any) -> Any:
    """JSON-safe: numpy scalars to floats, inf/nan to null."""
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_clean(v) for v in obj]
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj
