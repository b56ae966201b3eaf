"""Columns of the emulator's ground-truth trace: one CSV row per tick (protocol.records)."""

TRUTH_COLUMNS = (
    "tick", "t_s", "wall_s", "theta_m_ref_rad", "theta_m_rad", "theta_t_rad", "gauge_true_nm",
    "gauge_meas_nm", "encoder_rad", "payload_kg", "voltage_v", "drive_state", "fault_code",
    "cmd_sync_tick",
)
# cmd_sync_tick: the SyncTick stamp of the newest DRIVE_CMD the drive took (-1 before the first):
# (tick - cmd_sync_tick) mod 65536 is the round trip that command had, in ticks.

