"""Merging a HIL run's records into one per-tick trace with the SIL's column names.

Sources: the emulator's ground truth (one row per rig tick, with its wall time), the controller's
per-step CSV (keyed by the tick of the sensors it used; several files after a controller
restart), the console log (fault acks, with the rig time they took effect at). Scenario time is
rig time, the SYNC tick, from the rig's tick at the console's t = 0 (:func:`t0_tick`): no clock
is compared across hosts. The true round trip is forward + return delay + one tick of transport.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from emulator.plant import PlantParams
from protocol.frames import TICK_STAMP_MODULO
from protocol.timing import TS_S
from rig.records import tickcsv

TRUTH_COLUMNS = ("theta_m_ref_applied_rad", "theta_m_rad", "theta_t_rad", "gauge_true_nm",
                 "gauge_meas_nm", "encoder_rad", "payload_kg", "drive_state")
"""Trace columns taken from the emulator's ground truth (emulator.truth.TruthRow)."""
CONTROLLER_COLUMNS = {name: name for name in (
    "reference_rad", "theta_m_ref_sent_rad", "tip_estimate_rad", "omega_hat", "k_hat", "tau_hat",
    "mu_hat", "omega_ratio", "tau_ratio", "omega_locked", "tau_locked", "identifying")}
CONTROLLER_COLUMNS["controller_step_us"] = "step_us"
"""Trace column -> column of a controller's steps (controller.node.StepRow)."""


def merge(truth: dict[str, np.ndarray], cfg: dict[str, Any], controller_files: list[Path],
          t0_tick: float, duration_s: float, delay_changes: list[tuple[float, str, float]]
          ) -> dict[str, np.ndarray]:
    """Per-tick trace over [0, duration] of scenario time on rig time: t = (tick - t0_tick)·Ts,
    ``t0_tick`` the rig tick at the console's t = 0; ``truth`` the emulator's ground truth
    (tickcsv.read); delay_changes: (t [s], "delay" or "return-delay", the new delay [s]) as the
    gateway applied them."""
    t = (truth["tick"] - t0_tick) * TS_S
    keep = (t >= 0) & (t <= duration_s)
    ticks = truth["tick"][keep].astype(int)
    out = {"t_s": t[keep], "tick": ticks.astype(float),
           **{name: truth[name][keep] for name in TRUTH_COLUMNS},
           "set_point_late_s": _set_point_lateness(ticks, truth.get("cmd_due_tick"), keep)}
    index = {int(k): i for i, k in enumerate(ticks)}
    for name in CONTROLLER_COLUMNS:
        out[name] = np.full(len(ticks), np.nan)
    for path in controller_files:
        if not path.exists():  # a controller killed before it wrote its trace
            continue
        rows = tickcsv.read(path)
        if not rows or len(rows.get("tick", [])) == 0:
            continue
        where = [(index[int(k)], j) for j, k in enumerate(rows["tick"]) if int(k) in index]
        if not where:
            continue
        dst, src = map(np.array, zip(*where, strict=True))
        for name, column in CONTROLLER_COLUMNS.items():
            out[name][dst] = rows[column][src]
    _fill_forward(out, ("reference_rad", "omega_hat", "k_hat", "tau_hat", "mu_hat"))
    p = PlantParams.from_config(cfg)
    out["omega_truth"] = p.omega_at(out["payload_kg"])
    out["k_truth"] = np.full(len(ticks), p.stiffness_nm_per_rad)
    out["mu_truth"] = np.full(len(ticks), p.mu_s)
    out["tau_truth"] = _round_trip(out["t_s"], cfg, delay_changes)
    return out


def t0_tick(truth: dict[str, np.ndarray], t0_wall: float) -> float:
    """The rig tick at wall time ``t0_wall`` [s] of the rig's host (its ground truth's wall
    times): a one-host run's t = 0."""
    return float(np.interp(t0_wall, truth["wall_s"], truth["tick"]))


def wall_at(truth: dict[str, np.ndarray], tick: float) -> float:
    """The rig host's wall time [s] at rig tick ``tick`` (its ground truth's wall times)."""
    return float(np.interp(tick, truth["tick"], truth["wall_s"]))


def _set_point_lateness(ticks: np.ndarray, stamps: np.ndarray | None, keep: np.ndarray
                        ) -> np.ndarray:
    """How late [s] the drive applied the set point it applied at each tick: its tick minus the
    tick the gateway made the DRIVE_CMD due at (its SyncTick stamp, low 16 bits; 0 = on time);
    nan before the first command."""
    if stamps is None:
        return np.full(len(ticks), np.nan)
    stamp = stamps[keep].astype(int)
    lag = ((ticks - stamp) % TICK_STAMP_MODULO).astype(float)
    lag[stamp < 0] = np.nan
    return lag * TS_S


def _fill_forward(out: dict[str, np.ndarray], names: tuple[str, ...]) -> None:
    """Carry each column's last value over the ticks the controller did not step."""
    for name in names:
        x = out[name]
        idx = np.where(~np.isnan(x), np.arange(len(x)), -1)
        np.maximum.accumulate(idx, out=idx)
        out[name] = np.where(idx >= 0, x[np.maximum(idx, 0)], np.nan)


def _round_trip(t: np.ndarray, cfg: dict[str, Any],
                changes: list[tuple[float, str, float]]) -> np.ndarray:
    """The true round trip at each time: forward + return delay + one tick of transport."""
    delay = {"delay": np.full(len(t), cfg["link"]["forward_delay_s"]),
             "return-delay": np.full(len(t), cfg["link"]["return_delay_s"])}
    for at, kind, value in sorted(changes):
        delay[kind][t >= at] = value
    return delay["delay"] + delay["return-delay"] + TS_S


def events_from_trace(rows: dict[str, np.ndarray], kind: str) -> list[dict]:
    """Lock events (``kind = "lock_events"``: a sentinel's locked flag rising, with the model in
    use on the next row, where the retune shows) or restarts (``"restart_events"``: identifying
    rising; reason "trace") from a controller trace, with core ticks."""
    if len(rows.get("core_tick", [])) < 2:
        return []
    core = rows["core_tick"]
    if kind == "restart_events":
        rise = np.nonzero(np.diff(rows["identifying"]) > 0)[0] + 1
        return [{"reason": "trace", "tick": float(core[i])} for i in rise]
    out = []
    for name, value, extra in (("omega", "omega_hat", "k_hat"), ("tau", "tau_hat", "mu_hat")):
        rise = np.nonzero(np.diff(rows[f"{name}_locked"]) > 0)[0] + 1
        for i in rise:
            j = min(i + 1, len(core) - 1)
            out.append({"kind": name, "tick": float(core[i]), "value": float(rows[value][j]),
                        extra.split("_")[0]: float(rows[extra][j]), "source": "trace"})
    return sorted(out, key=lambda e: e["tick"])


def controller_events(summary: Path, trace: Path, index_of_tick: dict[int, int],
                      kind: str = "lock_events") -> list[dict]:
    """Lock (or restart) events of one controller process with ``tick`` = row of the merged
    trace (the core tick is mapped to the sensor tick of the step it happened in). A process
    killed before it wrote its summary leaves them in its trace: they are read from there."""
    if not trace.exists():
        return []
    rows = tickcsv.read(trace)
    try:
        events = json.loads(summary.read_text()).get(kind, [])
    except (OSError, ValueError):
        events = events_from_trace(rows, kind)
    sensor_tick = dict(zip(rows.get("core_tick", []), rows.get("tick", []), strict=True))
    out = []
    for ev in events:
        tick = sensor_tick.get(float(ev["tick"]))
        if tick is not None and int(tick) in index_of_tick:
            out.append({**ev, "tick": index_of_tick[int(tick)]})
    return out
