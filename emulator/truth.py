"""The emulator's ground truth: one row per rig tick (written as truth.csv by rig.records)."""

from __future__ import annotations

from typing import NamedTuple


class TruthRow(NamedTuple):
    """The rig's state at one tick, before the plant advances: times [s], angles [rad], torques
    [N·m], the motor voltage [V], the drive state and fault code (DBC values)."""

    tick: int
    t_s: float  # rig time: tick · Ts
    wall_s: float  # time.time() when the tick was served
    theta_m_ref_applied_rad: float  # the set point the drive applied this tick
    theta_m_rad: float
    theta_t_rad: float
    gauge_true_nm: float
    gauge_meas_nm: float  # what the GAUGE frame of this tick carried
    encoder_rad: float  # what the ENCODER frame of this tick carried
    payload_kg: float
    voltage_v: float
    drive_state: int
    fault_code: int
    cmd_due_tick: int
    """The SyncTick stamp of the newest DRIVE_CMD the drive took (-1 before the first): through
    the gateway the tick it was due at, so (tick - cmd_due_tick) mod 65536 is how many ticks late
    the drive took it; from a controller on the rig bus the tick it answers (its round trip)."""
