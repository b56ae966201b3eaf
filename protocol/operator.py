"""Payloads of the operator link's ``ref`` and ``telemetry/**`` keys (JSON, units in the names)."""

from __future__ import annotations

import json
import math
import time
from typing import Any


def encode_ref(r_rad: float, t_src: float | None = None) -> bytes:
    """The operator's tip reference [rad] with its source time (time.time())."""
    return json.dumps({"r_rad": float(r_rad), "t_src": time.time() if t_src is None else t_src}
                      ).encode()


def decode_ref(payload: bytes) -> float:
    """The tip reference [rad] of a ``ref`` payload; ValueError when it is not one."""
    try:
        value = float(json.loads(payload)["r_rad"])
    except (ValueError, KeyError, TypeError) as err:
        raise ValueError(f"ref payload: {err}") from None
    if not math.isfinite(value):
        raise ValueError("ref payload: r_rad must be finite")
    return value


def encode_telemetry(values: dict[str, Any]) -> bytes:
    """A telemetry sample: numbers, booleans and strings; non-finite numbers become null."""
    clean = {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
             for k, v in values.items() if isinstance(v, int | float | bool | str | type(None))}
    return json.dumps({**clean, "t_src": time.time()}).encode()


def decode_telemetry(payload: bytes) -> dict[str, Any]:
    return json.loads(payload)
