"""Columns of the emulator's ground-truth trace: one CSV row per tick (protocol.records)."""

TRUTH_COLUMNS = (
    "tick", "t_s", "wall_s", "theta_m_ref_rad", "theta_m_rad", "theta_t_rad", "gauge_true_nm",
    "gauge_meas_nm", "encoder_rad", "payload_kg", "voltage_v", "drive_state", "fault_code",
    "cmd_due_tick",
)
# cmd_due_tick: the SyncTick stamp of the newest DRIVE_CMD the drive took (-1 before the first).
# Through the gateway it is the tick the command was due at after the link delay, so
# (tick - cmd_due_tick) mod 65536 is how many ticks late the drive took it (0: on time); from a
# controller on the rig bus it is the tick the command answers (then that is its round trip).

