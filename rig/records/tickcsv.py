"""Per-tick CSV records of the processes: the emulator's ground truth (``truth.csv``, one row a rig
tick, columns ``emulator.truth.TruthRow``) and each controller process's steps
(``controller-N.csv``, one row a step, columns ``controller.node.StepRow``). The processes take
a writer's ``write`` as their record callback; rows are flushed often, so a killed process
leaves all but its last rows.
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path
from typing import IO

import numpy as np

FLUSH_EVERY = 250  # rows: half a second of ticks


class TickCsvWriter:
    """Writes rows of ``columns`` to ``path``; flushes every FLUSH_EVERY rows and on close."""

    def __init__(self, path: str | Path, columns: Sequence[str],
                 flush_every: int = FLUSH_EVERY) -> None:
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


def read(path: Path) -> dict[str, np.ndarray]:
    """Every column of a per-tick CSV as a float array (a cut last row is left out)."""
    with path.open(newline="") as fh:
        rows = list(csv.reader(fh))
    if len(rows) < 2:
        return {name: np.zeros(0) for name in (rows[0] if rows else [])}
    width = len(rows[0])
    body = rows[1:]
    if len(body[-1]) != width or not _numbers(body[-1]):
        body = body[:-1]  # written by a process that was killed
    data = np.array(body, dtype=float).reshape(-1, width)
    return {name: data[:, i] for i, name in enumerate(rows[0])}


def _numbers(row: list[str]) -> bool:
    try:
        [float(x) for x in row]
    except ValueError:
        return False
    return True
