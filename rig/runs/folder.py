"""Run folders ``runs/<scenario>-<timestamp>/`` (``-sil-`` for SIL runs): what a run writes there
is listed in DESIGN §5 and written by rig.runs.pipeline in the formats of rig.records."""

from __future__ import annotations

import time
from pathlib import Path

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
