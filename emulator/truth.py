"""Ground-truth trace of the emulator: one CSV row per tick (protocol.records.CsvRecorder)."""

from __future__ import annotations

from pathlib import Path

from protocol.records import CsvRecorder

TRUTH_COLUMNS = (
    "tick", "t_s", "wall_s", "theta_m_ref_rad", "theta_m_rad", "theta_t_rad", "gauge_true_nm",
    "gauge_meas_nm", "encoder_rad", "payload_kg", "voltage_v", "drive_state", "fault_code",
)


def TruthWriter(path: str | Path, flush_every: int = 250) -> CsvRecorder:  # noqa: N802
    """A recorder of TRUTH_COLUMNS rows at ``path``."""
    return CsvRecorder(path, TRUTH_COLUMNS, flush_every)
