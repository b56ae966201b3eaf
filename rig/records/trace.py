"""A run's per-tick trace (``trace.csv``, DESIGN §5): one row a rig tick, the same columns for SIL
and HIL (HIL adds ``tick``, ``set_point_late_s`` and ``controller_step_us``).

Times [s] from the scenario start, angles [rad], torques [N·m]. ``reference_rad`` is the
operator's tip reference, ``theta_m_ref_sent_rad`` the set point the controller sent at the tick,
``theta_m_ref_applied_rad`` the one the drive applied then (one round trip later), the ``*_hat``
columns the model in use, the ``*_truth`` ones the plant's (``tau_truth`` the round trip).
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from rig.records import tickcsv

Trace = dict[str, np.ndarray]
TRACE = "trace.csv"
"""A run's trace, in its run folder."""
COMPARISON_TRACE = "trace-comparison.csv"
"""The trace of a SIL run's [compare] run, beside it."""


def write(path: Path, trace: Trace) -> Path:
    """One row per tick, columns in the trace's order, 9 significant digits."""
    names = list(trace)
    data = np.column_stack([trace[n] for n in names])
    row = ",".join(["%.9g"] * len(names)) + "\r\n"  # csv's dialect: one %-format a row
    with path.open("w", newline="") as fh:
        csv.writer(fh).writerow(names)
        fh.write("".join([row % values for values in map(tuple, data.tolist())]))
    return path


def read(path: Path) -> Trace:
    return tickcsv.read(path)
