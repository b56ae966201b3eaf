"""Merging a HIL run's records (rig.runs.merge): events of a controller killed before it wrote its
summary, the set points' lateness from the due stamps."""

from __future__ import annotations

import numpy as np
import pytest

from rig.runs.merge import events_from_trace
from tests.conftest import REPO


def trace_rows() -> dict[str, np.ndarray]:
    n = 10
    rows = {name: np.zeros(n) for name in ("omega_locked", "tau_locked", "identifying")}
    rows["core_tick"] = np.arange(100, 100 + n, dtype=float)
    rows["tau_hat"] = np.where(np.arange(n) >= 6, 0.462, 0.5)  # retuned the tick after the lock
    rows["mu_hat"] = np.where(np.arange(n) >= 6, 0.029, 0.03)
    rows["omega_hat"], rows["k_hat"] = np.full(n, 11.5), np.full(n, 1.66)
    rows["tau_locked"][5:] = 1
    rows["identifying"][2:7] = 1
    return rows


def test_locks_and_restarts_are_read_from_the_trace() -> None:
    rows = trace_rows()
    (lock,) = events_from_trace(rows, "lock_events")
    assert lock["kind"] == "tau" and lock["tick"] == 105.0
    assert lock["value"] == pytest.approx(0.462) and lock["mu"] == pytest.approx(0.029)
    assert events_from_trace(rows, "restart_events") == [{"reason": "trace", "tick": 102.0}]


TS = 0.002


def test_set_point_lateness_is_read_from_the_due_stamps_across_the_16_bit_wrap() -> None:
    from rig.runs.merge import _set_point_lateness

    ticks = np.array([65540, 65541, 65542, 65543])
    stamps = np.array([-1, 65541 & 0xFFFF, 65541 & 0xFFFF, (65543 - 3) & 0xFFFF])
    got = _set_point_lateness(ticks, stamps, np.ones(4, dtype=bool))
    assert np.isnan(got[0])
    assert got[1:] == pytest.approx([0.0, TS, 3 * TS])


def test_a_controller_killed_before_it_wrote_its_trace_leaves_nan_rows(tmp_path) -> None:
    from controller.node import StepRow
    from emulator.truth import TruthRow
    from rig import config
    from rig.records import tickcsv
    from rig.records.tickcsv import TickCsvWriter
    from rig.runs.merge import controller_events, merge, t0_tick

    t0 = 1000.0
    truth = TickCsvWriter(tmp_path / "truth.csv", TruthRow._fields)
    for tick in range(20):
        truth.write(TruthRow(tick, tick * TS, t0 + tick * TS, *[0.0] * 6, 0.05, 0.0, 1, 0, -1))
    truth.close()
    first = TickCsvWriter(tmp_path / "controller-1.csv", StepRow._fields)
    for tick in range(10):
        first.write(StepRow(tick, tick * TS, 0.1, *[0.0] * 14, 0, tick, 1))
    first.close()
    files = [tmp_path / "controller-1.csv", tmp_path / "controller-2.csv"]  # the 2nd never wrote
    rows = tickcsv.read(tmp_path / "truth.csv")
    assert t0_tick(rows, t0) == 0.0
    out = merge(rows, config.load(REPO / "hil.toml"), files, t0_tick(rows, t0), 1.0, [])
    assert len(out["tick"]) == 20
    assert np.all(out["reference_rad"][:10] == 0.1)
    assert np.all(np.isnan(out["controller_step_us"][10:]))
    assert controller_events(tmp_path / "controller-2.json", files[1], {}, "lock_events") == []


def test_scenario_time_is_rig_time_whatever_the_wall_times() -> None:
    from rig import config
    from rig.runs.merge import merge, t0_tick, wall_at

    ticks = np.arange(100, 200, dtype=float)
    walls = 5000.0 + ticks * TS + np.where(ticks % 7 == 0, 0.0015, 0.0)  # late ticks
    truth = {name: np.zeros(len(ticks)) for name in
             ("theta_m_ref_applied_rad", "theta_m_rad", "theta_t_rad", "gauge_true_nm",
              "gauge_meas_nm", "encoder_rad", "drive_state")}
    truth.update(tick=ticks, wall_s=walls, payload_kg=np.full(len(ticks), 0.05),
                 cmd_due_tick=np.full(len(ticks), -1.0))
    out = merge(truth, config.load(REPO / "hil.toml"), [], 120.25, 0.1, [])
    assert out["tick"][0] == 121 and len(out["tick"]) == 50
    assert np.allclose(out["t_s"], (out["tick"] - 120.25) * TS), "ticks, not wall times"
    assert t0_tick(truth, wall_at(truth, 150.0)) == 150.0
