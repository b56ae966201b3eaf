"""Reading recorded traces for ``hil identify``: a CSV (t, theta_ref, theta_m, gauge) or a CAN log.

A CAN log (any python-can format: candump .log, .asc, .blf, ...) is decoded with the DBC: one
sample per ENCODER frame, the GAUGE frame of the same tick, and theta_ref the set point the drive
applied at that tick: the newest DRIVE_CMD heard before it that was due (its SyncTick; through the
link gateway, commands are on the bus link.playout_lead_s before they are due). Frames that fail
the E2E/range checks are skipped. Units: s, rad, rad, N·m.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from emulator.drive import SetPointQueue
from protocol.errors import InputError
from protocol.frames import TICK_STAMP_MODULO, FrameChecker
from rig.records import buslog

CSV_COLUMNS = ("t", "theta_ref", "theta_m", "gauge")
Trace = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


class TraceError(InputError):
    """A trace file that cannot be read, with the reason."""


def load_trace(path: str | Path, skipped: list[int] | None = None) -> Trace:
    """(t, theta_ref, theta_m, gauge) arrays of ``path``; the numbers of the lines of a candump
    log that are no frames (skipped) are appended to ``skipped``."""
    path = Path(path)
    if not path.is_file():
        raise TraceError(f"{path}: no such file")
    if path.suffix.lower() == ".csv":
        return _load_csv(path)
    return _load_can_log(path, [] if skipped is None else skipped)


def _load_csv(path: Path) -> Trace:
    try:
        return _read_csv(path)
    except UnicodeDecodeError:
        raise TraceError(f"{path}: not a text CSV file; expected columns "
                         f"{', '.join(CSV_COLUMNS)}") from None


def _read_csv(path: Path) -> Trace:
    with path.open(newline="") as fh:
        reader = csv.DictReader(fh)
        missing = [c for c in CSV_COLUMNS if c not in (reader.fieldnames or [])]
        if missing:
            raise TraceError(f"{path}: missing column(s) {', '.join(missing)}; "
                             f"expected {', '.join(CSV_COLUMNS)}")
        rows = []
        for r in reader:
            rows.append(_row(path, reader.line_num, r, rows[-1][0] if rows else -math.inf))
    if len(rows) < 10:
        raise TraceError(f"{path}: {len(rows)} samples; need at least 10")
    data = np.array(rows)
    return data[:, 0], data[:, 1], data[:, 2], data[:, 3]


def _row(path: Path, line: int, r: dict[str, str], t_before: float) -> list[float]:
    """One sample of the CSV: finite numbers, time increasing."""
    try:
        row = [float(r[c]) for c in CSV_COLUMNS]
    except (TypeError, ValueError) as err:
        raise TraceError(f"{path}: line {line}: {err}") from None
    for column, value in zip(CSV_COLUMNS, row, strict=True):
        if not math.isfinite(value):
            raise TraceError(f"{path}: line {line}: {column} = {value}: must be a finite number")
    if not row[0] > t_before:
        raise TraceError(f"{path}: line {line}: t = {row[0]:g}: must increase (the line "
                         f"before has {t_before:g})")
    return row


def _load_can_log(path: Path, skipped: list[int]) -> Trace:
    checker = FrameChecker()
    theta_ref = 0.0
    gauge_by_tick: dict[int, float] = {}
    encoder: list[tuple[float, int, float, float]] = []
    try:
        frames = list(buslog.frames(path, skipped))
    except InputError as err:
        raise TraceError(str(err)) from None
    set_points: SetPointQueue[float] = SetPointQueue(TICK_STAMP_MODULO // 4)
    tick = 0  # the newest ENCODER tick, unwrapped
    for frame in frames:
        checked = checker.check(frame)
        if not checked.accepted:
            continue
        sig = checked.signals
        if checked.name == "DRIVE_CMD":  # applied at its due tick (SyncTick), as the drive does
            set_points.push(tick, int(sig["SyncTick"]), sig["ThetaMRef"])
        elif checked.name == "GAUGE":
            gauge_by_tick[int(sig["Tick"])] = sig["GaugeTorque"]
        elif checked.name == "ENCODER":
            tick += (int(sig["Tick"]) - tick) % TICK_STAMP_MODULO
            taken = set_points.take(tick)
            theta_ref = theta_ref if taken is None else taken
            encoder.append((frame.timestamp, int(sig["Tick"]), sig["ThetaM"], theta_ref))
    rows = [(t, ref, th, gauge_by_tick[tick]) for t, tick, th, ref in encoder
            if tick in gauge_by_tick]
    if len(rows) < 10:
        raise TraceError(f"{path}: {len(rows)} ENCODER/GAUGE samples decoded; need at least 10")
    data = np.array(rows)
    return data[:, 0] - data[0, 0], data[:, 1], data[:, 2], data[:, 3]
