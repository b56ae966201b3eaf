"""Timing figures of the link: bounded sample stores and their percentiles (microseconds)."""

from __future__ import annotations

from array import array
from collections.abc import Iterable

import numpy as np

MAX_TIMING_SAMPLES = 1 << 20  # per figure: 8 MB, the last ~9 min of return-path frames


class RecentSamples:
    """Timing samples [s]: the most recent ``cap`` of them (the oldest half goes when full), so a
    gateway that runs for days keeps bounded memory; ``total`` counts every sample."""

    __slots__ = ("values", "total", "cap")

    def __init__(self, cap: int = MAX_TIMING_SAMPLES) -> None:
        self.values, self.total, self.cap = array("d"), 0, cap

    def append(self, value: float) -> None:
        self.values.append(value)
        self.total += 1
        if len(self.values) >= self.cap:
            del self.values[: self.cap // 2]

    def extend(self, values: Iterable[float]) -> None:
        for value in values:
            self.append(value)

    def since(self, total: int) -> array:
        """The samples after the first ``total`` (as many of them as are kept)."""
        return self.values[max(0, len(self.values) - (self.total - total)):]


def timing_stats_us(samples_s: RecentSamples | array | list[float]) -> dict[str, float]:
    """Count, p50, p99 and max of time samples [s] in microseconds, and the fraction > 1 ms."""
    if isinstance(samples_s, RecentSamples):
        samples_s = samples_s.values
    a = np.frombuffer(samples_s, dtype=float) if isinstance(samples_s, array) else \
        np.asarray(samples_s, dtype=float)
    if a.size == 0:
        nan = float("nan")
        return {"n": 0, "p50_us": nan, "p99_us": nan, "max_us": nan, "over_1ms": nan}
    us = a * 1e6
    return {"n": int(us.size), "p50_us": float(np.percentile(us, 50)),
            "p99_us": float(np.percentile(us, 99)), "max_us": float(us.max()),
            "over_1ms": float(np.mean(us > 1000.0))}
