"""Ground-truth trace of the emulator: one CSV row per tick, flushed often so nothing is lost."""

from __future__ import annotations

import csv
from pathlib import Path
from typing import IO

TRUTH_COLUMNS = (
    "tick", "t_s", "theta_m_ref_rad", "theta_m_rad", "theta_t_rad", "gauge_true_nm",
    "gauge_meas_nm", "encoder_rad", "payload_kg", "voltage_v", "drive_state", "fault_code",
)


class TruthWriter:
    """Writes TRUTH_COLUMNS rows to ``path``; flushes every ``flush_every`` rows and on close."""

    def __init__(self, path: str | Path, flush_every: int = 250) -> None:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        self._fh: IO[str] = open(path, "w", newline="")  # noqa: SIM115 - closed in close()
        self._csv = csv.writer(self._fh)
        self._csv.writerow(TRUTH_COLUMNS)
        self._flush_every = flush_every
        self._rows = 0

    def write(self, row: tuple) -> None:
        self._csv.writerow(row)
        self._rows += 1
        if self._rows % self._flush_every == 0:
            self._fh.flush()

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.flush()
            self._fh.close()
