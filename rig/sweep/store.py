"""``results.csv`` of a sweep: one row per cell (grid values, seed, variant, verdicts, figures,
error, worker, wall time), written as each cell finishes, so a stopped sweep keeps what it ran,
and read back by a rerun into the same folder, which reuses the rows of cells it would run again.

Numbers are written with Python's shortest round-trip repr, so a table is the same bit for bit
whichever executor produced it (the TIMING columns aside); an empty field is a figure the run
did not compute.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import IO, Any

from rig.sweep.cell import TIMING

RESULTS = "results.csv"
HEAD = ("index", "cell_id", "variant", "seed")
VERDICTS = ("passed", "stable")


def columns(grid_keys: list[str], figures: tuple[str, ...]) -> list[str]:
    """The header of a sweep's table."""
    return [*HEAD, *grid_keys, *VERDICTS, *figures, "error", *TIMING]


def format_value(value: Any) -> str:
    """A cell of the CSV: '' for None, true/false, repr for floats (inf, nan as such)."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):  # numpy floats too, written as Python's
        return repr(float(value)) if math.isfinite(value) else str(float(value))
    return str(value)


def parse_value(text: str) -> Any:
    """The inverse of :func:`format_value` for the figure and verdict columns."""
    if text == "":
        return None
    if text in ("true", "false"):
        return text == "true"
    try:
        return float(text)
    except ValueError:
        return text


class ResultsTable:
    """The open ``results.csv`` of one sweep folder."""

    def __init__(self, folder: Path, header: list[str]) -> None:
        self.path = folder / RESULTS
        self.header = header
        self._fh: IO[str] | None = None
        self._writer: csv.DictWriter | None = None

    def finished(self) -> dict[str, dict[str, Any]]:
        """Rows of an earlier run in this folder that finished without error, by cell id
        (figures parsed back; none when there is no table)."""
        if not self.path.exists():
            return {}
        with self.path.open(newline="") as fh:
            rows = list(csv.DictReader(fh))
        out = {}
        for row in rows:
            if row.get("cell_id") and not row.get("error") and row.get("passed") in VERDICTS_OK:
                out[row["cell_id"]] = {k: parse_value(v) for k, v in row.items() if k}
        return out

    def open(self) -> None:
        """Start the table afresh: the header, then rows as they come."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh = self.path.open("w", newline="")
        self._writer = csv.DictWriter(self._fh, self.header, extrasaction="ignore")
        self._writer.writeheader()
        self._fh.flush()

    def append(self, row: dict[str, Any]) -> None:
        """Write one row now (flushed: a stopped sweep keeps it)."""
        assert self._writer is not None and self._fh is not None
        self._writer.writerow({k: format_value(row.get(k)) for k in self.header})
        self._fh.flush()

    def close(self, rows: list[dict[str, Any]]) -> None:
        """Rewrite the table with ``rows`` in cell order and close it."""
        if self._fh is not None:
            self._fh.close()
        self.open()
        for row in sorted(rows, key=lambda r: r["index"]):
            self.append(row)
        assert self._fh is not None
        self._fh.close()
        self._fh = None


VERDICTS_OK = ("true", "false")
