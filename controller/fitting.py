"""Delay fits beside the tick loop (MATH.md §3: the exact-delay fit is O(N), 1-5 ms here).

The tick thread takes a fit job (a snapshot of the samples and the warm start) when the
supervisor wants one, a worker thread runs it, and the tick thread applies the result at its next
poll, so a fit never holds a controller step. The interpreter's switch interval is cut to 0.5 ms so
that the worker cannot keep the tick thread waiting for the GIL for long.
"""

from __future__ import annotations

import sys
import threading
import time
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any

SWITCH_INTERVAL_S = 0.0005


class FitRunner:
    """Runs ``supervisor``'s delay fits in one worker thread, one at a time."""

    def __init__(self, supervisor: Any, offload: bool = True) -> None:
        self.supervisor = supervisor
        self.offloaded = offload
        supervisor.inline_fit = not self.offloaded
        sys.setswitchinterval(SWITCH_INTERVAL_S)
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="delay-fit")
        self._future: Future | None = None
        self._lock = threading.Lock()
        self.durations_s: list[float] = []
        self.skipped = 0

    def submit_if_wanted(self) -> None:
        """Start the wanted fit unless one is running (then the next wanted one catches up)."""
        if not (self.offloaded and self.supervisor.wants_fit):
            return
        if self._future is not None:
            self.skipped += 1
            return
        job = self.supervisor.take_fit_job()
        if job is not None:
            self._future = self._pool.submit(self._timed, job)

    def poll(self) -> None:
        """Apply a finished fit (tick thread)."""
        if self._future is not None and self._future.done():
            result, elapsed = self._future.result()
            self._future = None
            self.durations_s.append(elapsed)
            self.supervisor.apply_fit_result(result)

    def stats(self) -> dict[str, float]:
        import numpy as np

        d = np.array(self.durations_s) * 1e3
        if d.size == 0:
            return {"fits": 0, "skipped": self.skipped}
        return {"fits": int(d.size), "skipped": self.skipped, "p50_ms": float(np.median(d)),
                "max_ms": float(d.max())}

    def close(self) -> None:
        self._pool.shutdown(wait=False, cancel_futures=True)

    @staticmethod
    def _timed(job: Any) -> tuple[Any, float]:
        start = time.perf_counter()
        result = job()
        return result, time.perf_counter() - start
