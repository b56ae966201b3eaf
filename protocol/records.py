"""Per-tick CSV records (ground truth, controller trace): flushed often so nothing is lost."""

from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path
from typing import IO


class CsvRecorder:
    """Writes rows of ``columns`` to ``path``; flushes every ``flush_every`` rows and on close."""

    def __init__(self, path: str | Path, columns: Sequence[str], flush_every: int = 250) -> None:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        self.columns = tuple(columns)
        self._fh: IO[str] = open(path, "w", newline="")  # noqa: SIM115 - closed in close()
        self._csv = csv.writer(self._fh)
        self._csv.writerow(self.columns)
        self._flush_every = flush_every
        self._rows = 0

    def write(self, row: Sequence[object]) -> None:
        self._csv.writerow(row)
        self._rows += 1
        if self._rows % self._flush_every == 0:
            self._fh.flush()

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.flush()
            self._fh.close()
