"""Columns of the emulator's ground-truth trace: one CSV row per tick (protocol.records)."""

TRUTH_COLUMNS = (
    "tick", "t_s", "wall_s", "theta_m_ref_rad", "theta_m_rad", "theta_t_rad", "gauge_true_nm",
    "gauge_meas_nm", "encoder_rad", "payload_kg", "voltage_v", "drive_state", "fault_code",
)

