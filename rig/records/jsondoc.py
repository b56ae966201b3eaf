"""The JSON documents of a run folder: ``metrics.json`` (DESIGN §5), ``run.json`` (what the
orchestrator did), the processes' summaries (``gateway.json``, ``emulator.json``,
``controller-N.json``) and ``console.json``. Written strict JSON (numpy numbers as numbers, inf
and nan as null); read leniently (a missing or cut file reads as ``{}``: a killed process)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

METRICS = "metrics.json"
"""A run's figures and verdict (DESIGN §5), in its run folder."""


def write(path: Path, body: dict[str, Any]) -> Path:
    path.write_text(json.dumps(_clean(body), indent=1, default=str))
    return path


def read(path: Path) -> dict[str, Any]:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return {}


def _clean(obj: Any) -> Any:
    """JSON-safe: numpy scalars to Python numbers, inf/nan to null."""
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_clean(v) for v in obj]
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj
