"""The ``metrics.json`` body of a run (DESIGN §5): the metrics of its trace (rig.runs.metrics), the
named figures its expectations bound, their verdicts; for a HIL run also the timing of the rig
clock, the link and the controller, and the bus figures, read from the processes' records.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from emulator.drive import ENABLED, FAULT
from protocol.frames import bits_on_wire
from protocol.timing import TS_S
from rig.records import buslog, jsondoc, tickcsv
from rig.records.buslog import BUS_LOG
from rig.runs import merge
from rig.runs import metrics as M
from rig.runs.orchestrator import RunState
from rig.scenario import Scenario

if TYPE_CHECKING:  # the SIL loop's numerics load only with a SIL run
    from rig.runs.sil import SimResult


def evaluate_sil(result: SimResult, scenario: Scenario, mode: str = "sil") -> dict[str, Any]:
    """metrics.json body of one SIL result: metrics, timing, summary figures, the expectations
    of ``mode`` (``hil``: judge a SIL run as the bus run would be)."""
    body = M.compute(result.trace, result.locks, result.events, scenario, result.cfg,
                     result.restarts)
    steps = result.step_us if result.step_us.size else np.full(1, np.nan)
    body["timing"] = {"controller_step_p50_us": float(np.percentile(steps, 50)),
                      "controller_step_p99_us": float(np.percentile(steps, 99)),
                      "controller_step_max_us": float(steps.max()),
                      "realtime_factor": result.realtime_factor}
    body["safety"] = {**result.safety, "drive_faults": _drive_faults(result.trace)}
    figures = M.summary(body)
    figures["sim.realtime_factor"] = result.realtime_factor
    figures.update(_safety_figures(body["safety"]))
    return _judge(body, scenario, figures, mode)


@dataclass
class Merged:
    """A HIL run's records merged on scenario time (rig.runs.merge): the per-tick trace, the
    scenario's start and end on the rig host's clock [s], and the faults the console had
    acknowledged."""

    trace: dict[str, np.ndarray]
    walls: tuple[float, float]
    acks: list[dict[str, Any]]


def hil_base(scenario: Scenario, state: RunState) -> dict[str, Any]:
    """What a HIL run's metrics.json says whatever its records: the scenario, how it ended."""
    base = {"scenario": scenario.name, "mode": "hil", "description": scenario.description,
            "duration_s": scenario.duration_s, "cut_short": state.cut_short}
    if state.reason:
        base["reason"] = state.reason
    return base


def merge_hil(folder: Path, cfg: dict[str, Any], scenario: Scenario, state: RunState
              ) -> Merged | None:
    """The records of the HIL run ``folder`` merged on scenario time (None when nothing was
    recorded), also when it was cut short."""
    console = jsondoc.read(folder / "console.json")
    t0 = state.t0_wall
    truth = tickcsv.read(folder / "truth.csv") if (folder / "truth.csv").exists() else {}
    if t0 is None or len(truth.get("tick", [])) == 0:
        return None
    start = state.t0_tick if state.t0_tick is not None else merge.t0_tick(truth, t0)
    acks = [e for e in console.get("log", []) if e.get("kind") == "fault"]
    delays = [(_effective_s(a, start, t0), a["fault"], a["value"]) for a in acks
              if a.get("fault") in ("delay", "return-delay") and a.get("effective_wall_s")]
    files = [trace for trace, _ in state.controller_files]
    trace = merge.merge(truth, cfg, files, start, scenario.duration_s, delays)
    if len(trace["t_s"]) == 0:
        return None
    walls = (merge.wall_at(truth, start),
             merge.wall_at(truth, start + scenario.duration_s / TS_S))
    if np.isnan(trace["reference_rad"]).all():  # no controller record (an external one):
        trace["reference_rad"] = np.array([scenario.reference(t) for t in trace["t_s"]])
    return Merged(trace, walls, acks)


def evaluate_hil(folder: Path, cfg: dict[str, Any], scenario: Scenario, state: RunState,
                 merged: Merged | None) -> dict[str, Any]:
    """metrics.json body of a HIL run folder from its ``merged`` records (None: nothing was
    recorded, the run is cut short)."""
    base = hil_base(scenario, state)
    if merged is None:
        return {**base, "passed": False, "cut_short": True, "moves": [], "events": [],
                "estimates": {}, "timing": {}, "bus": {}, "expectations": [],
                "reason": base.get("reason", "nothing was recorded")}
    trace = merged.trace
    index = {int(k): i for i, k in enumerate(trace["tick"])}
    locks, restarts = ([ev for tr, sm in state.controller_files
                        for ev in merge.controller_events(sm, tr, index, kind)]
                       for kind in ("lock_events", "restart_events"))
    events = [{"at_s": e.at_s, "kind": e.kind, "value": e.value} for e in scenario.events
              if e.kind != "controller_restart"] + state.restarts
    emulator = jsondoc.read(folder / "emulator.json")
    gateway = jsondoc.read(folder / "gateway.json")
    controllers = [jsondoc.read(sm) for _, sm in state.controller_files]
    body = {**base, **M.compute(trace, locks, events, scenario, cfg, restarts)}
    body["timing"] = _timing(emulator, gateway, trace)
    body["realtime"] = M.realtime_held(body["timing"], cfg)
    body["bus"] = _bus(folder, state, emulator, controllers, merged.walls, cfg["bus"]["bitrate"])
    body["link"] = gateway.get("release_error", {})
    body["faults"] = merged.acks
    body["safety"] = {**_envelope_counts(emulator, controllers),
                      "drive_faults": _drive_faults(trace)}
    figures = M.summary(body)
    figures["bus.lost_frames"] = body["bus"].get("lost_frames")
    figures["timing.late_ticks"] = body["timing"].get("late_ticks")
    figures.update(_safety_figures(body["safety"]))
    return _judge(body, scenario, figures, "hil", complete=not state.cut_short)


def _judge(body: dict[str, Any], scenario: Scenario, figures: dict[str, Any], mode: str,
           complete: bool = True) -> dict[str, Any]:
    """Add the summary figures, the expectations of ``mode`` and the verdict to ``body``."""
    body["summary"] = figures
    body["expectations"] = M.check(scenario.expectations, figures, mode,
                                   body.get("identifies", True))
    body["passed"] = complete and all(x["ok"] for x in body["expectations"])
    return body


def _timing(emulator: dict[str, Any], gateway: dict[str, Any], trace: dict[str, np.ndarray]
            ) -> dict[str, Any]:
    """Timing figures from the emulator's and the gateway's summaries and the merged trace."""
    lateness = emulator.get("lateness", {})
    steps = trace["controller_step_us"][~np.isnan(trace["controller_step_us"])]
    release = gateway.get("release_error", {}).get("all", {})
    answer = gateway.get("answer_lag", {})
    return {"tick_lateness_p50_us": lateness.get("p50_us"),
            "tick_lateness_p99_us": lateness.get("p99_us"),
            "tick_lateness_max_us": lateness.get("max_us"),
            "late_ticks": lateness.get("late_ticks"),
            "controller_step_p99_us": float(np.percentile(steps, 99)) if steps.size else None,
            "loop_latency_p99_ms": (release.get("p99_us") or 0.0) / 1000 if release else None,
            "controller_answer_p50_ms": _ms(answer.get("p50_us")),
            "controller_answer_p99_ms": _ms(answer.get("p99_us")),
            **_set_point_figures(trace)}


def _ms(us: float | None) -> float | None:
    return None if us is None else us / 1000


def _set_point_figures(trace: dict[str, np.ndarray]) -> dict[str, float | None]:
    """How faithful the link was: the share of enabled ticks whose applied set point was the one
    due then (so it had the link's round trip), and the p99 / max of its lateness [ms]."""
    enabled = (trace["drive_state"] == ENABLED) & np.isfinite(trace["set_point_late_s"])
    if not enabled.any():
        return {"set_point_on_time_pct": None, "set_point_late_p99_ms": None,
                "set_point_late_max_ms": None}
    late = trace["set_point_late_s"][enabled]
    return {"set_point_on_time_pct": float(np.mean(late < TS_S / 2) * 100),
            "set_point_late_p99_ms": float(np.percentile(late, 99) * 1000),
            "set_point_late_max_ms": float(late.max() * 1000)}


def _envelope_counts(emulator: dict[str, Any], controllers: list[dict[str, Any]]
                     ) -> dict[str, int | None]:
    """The envelope's counts (DESIGN §3): set points the controllers clamped (None: no flexhil
    controller ran to count them, e.g. an external one), the drive dropped."""
    saturated = [c["saturated"] for c in controllers if "saturated" in c]
    return {"saturated": sum(saturated) if saturated else None,
            "implausible": emulator.get("received", {}).get("implausible", 0)}


def _drive_faults(trace: dict[str, np.ndarray]) -> int:
    """How often the drive went into FAULT (any cause: watchdog, envelope, following error)."""
    faulted = (trace["drive_state"] == FAULT).astype(int)
    return int(faulted[:1].sum() + np.sum(np.diff(faulted) == 1))


def _safety_figures(safety: dict[str, int]) -> dict[str, int | None]:
    return {f"safety.{name}": safety.get(name)
            for name in ("saturated", "implausible", "drive_faults")}


def _effective_s(ack: dict[str, Any], t0_tick: float, t0_wall: float) -> float:
    """Scenario time [s] an acknowledged fault took effect at: from the rig time it carries,
    else (an older rig) from its wall time."""
    if ack.get("rig_t_s") is not None:
        return float(ack["rig_t_s"]) - t0_tick * TS_S
    return float(ack["effective_wall_s"]) - t0_wall


def _bus(folder: Path, state: RunState, emulator: dict[str, Any],
         controllers: list[dict[str, Any]], walls: tuple[float, float], bitrate: int
         ) -> dict[str, Any]:
    """Bus figures over the scenario, ``walls`` its start and end on the rig host's clock."""
    duration_s = walls[1] - walls[0]
    frames = buslog.count_frames(state.bus_log or folder / BUS_LOG, *walls)
    bad = emulator.get("dropped", 0) + sum(
        sum(v for k, v in c.get("received", {}).items() if k not in ("ok", "lost"))
        for c in controllers)
    lost = emulator.get("lost_frames", 0) + sum(c.get("lost_frames", 0) for c in controllers)
    load = frames * bits_on_wire(8) / max(duration_s, 1e-9) / bitrate * 100
    return {"frames": frames, "bad_frames": bad, "lost_frames": lost, "load_pct": load}
