"""A complete HIL run of a scenario: orchestrate, merge the records, metrics, plots, report."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from protocol.frames import bits_on_wire, choice_values
from protocol.timing import TS_S
from rig.runs import folder as runfolder
from rig.runs import merge as hiltrace
from rig.runs import metrics as M
from rig.runs import report
from rig.runs.orchestrator import Orchestrator, RunState, write_state
from rig.scenario import Scenario

ENABLED = choice_values("DRIVE_STATUS", "State")["ENABLED"]


def run(scenario: Scenario, base_cfg: dict[str, Any], config_path: str, overrides: list[str],
        root: Path = runfolder.RUNS, progress: Callable[[float], None] | None = None,
        on_orchestrator: Callable[[Orchestrator], None] | None = None
        ) -> tuple[dict[str, Any], Path]:
    """Run ``scenario`` over the bus and link in real time; write and return its run folder."""
    cfg = scenario.config(base_cfg)
    folder = runfolder.new_folder(scenario.name, "hil", root)
    orchestrator = Orchestrator(cfg, scenario, folder, config_path, overrides, progress)
    if on_orchestrator:
        on_orchestrator(orchestrator)
    state = orchestrator.run()
    write_state(folder / "run.json", state)
    body = evaluate(folder, cfg, scenario, state)
    runfolder.write_metrics(folder / "metrics.json", body)
    return body, folder


def evaluate(folder: Path, cfg: dict[str, Any], scenario: Scenario, state: RunState
             ) -> dict[str, Any]:
    """metrics.json body of a HIL run folder (whatever was recorded, even when cut short)."""
    console = _read_json(folder / "console.json")
    t0 = state.t0_wall
    base = {"scenario": scenario.name, "mode": "hil", "description": scenario.description,
            "duration_s": scenario.duration_s, "cut_short": state.cut_short}
    if t0 is None or not (folder / "truth.csv").exists():
        return {**base, "passed": False, "cut_short": True, "moves": [], "events": [],
                "estimates": {}, "timing": {}, "bus": {}, "expectations": []}
    acks = [e for e in console.get("log", []) if e.get("kind") == "fault"]
    delays = [(a["effective_wall_s"] - t0, a["value"]) for a in acks
              if a.get("fault") == "delay" and a.get("effective_wall_s")]
    files = [trace for trace, _ in state.controller_files]
    trace = hiltrace.merge(folder, cfg, files, t0, scenario.duration_s, delays)
    runfolder.write_trace(folder / "trace.csv", trace)
    index = {int(k): i for i, k in enumerate(trace["tick"])}
    locks, restarts = ([ev for tr, sm in state.controller_files
                        for ev in hiltrace.controller_events(sm, tr, index, kind)]
                       for kind in ("lock_events", "restart_events"))
    events = [{"at_s": e.at_s, "kind": e.kind, "value": e.value} for e in scenario.events
              if e.kind != "controller_restart"] + state.restarts
    body = {**base, **M.compute(trace, locks, events, scenario, cfg, restarts)}
    body["timing"] = _timing(folder, trace)
    body["bus"] = _bus(folder, state, scenario.duration_s, cfg["bus"]["bitrate"])
    body["link"] = _read_json(folder / "gateway.json").get("release_error", {})
    body["faults"] = acks
    figures = M.summary(body)
    figures["bus.lost_frames"] = body["bus"].get("lost_frames")
    figures["timing.late_ticks"] = body["timing"].get("late_ticks")
    body["summary"] = figures
    body["expectations"] = M.check(scenario.expectations, figures, "hil")
    body["passed"] = not state.cut_short and all(x["ok"] for x in body["expectations"])
    _report(folder, cfg, body, trace)
    return body


def _timing(folder: Path, trace: dict[str, np.ndarray]) -> dict[str, Any]:
    lateness = _read_json(folder / "emulator.json").get("lateness", {})
    steps = trace["controller_step_us"][~np.isnan(trace["controller_step_us"])]
    gateway = _read_json(folder / "gateway.json")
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


def _bus(folder: Path, state: RunState, duration_s: float, bitrate: int) -> dict[str, Any]:
    emulator = _read_json(folder / "emulator.json")
    controllers = [_read_json(sm) for _, sm in state.controller_files]
    t0 = state.t0_wall or 0.0
    frames = _count_frames(folder / "bus.log", t0, t0 + duration_s)
    bad = emulator.get("dropped", 0) + sum(
        sum(v for k, v in c.get("received", {}).items() if k not in ("ok", "lost"))
        for c in controllers)
    lost = emulator.get("lost_frames", 0) + sum(c.get("lost_frames", 0) for c in controllers)
    load = frames * bits_on_wire(8) / max(duration_s, 1e-9) / bitrate * 100
    return {"frames": frames, "bad_frames": bad, "lost_frames": lost, "load_pct": load}


def _report(folder: Path, cfg: dict[str, Any], body: dict[str, Any],
            trace: dict[str, np.ndarray]) -> None:
    deltas = (cfg["sentinel"]["omega"]["delta"], cfg["sentinel"]["tau"]["delta"])
    images = [report.plot_tip(folder / "tip.png", trace, None, "", body.get("outages", [])),
              report.plot_estimates(folder / "estimates.png", trace),
              report.plot_sentinels(folder / "sentinels.png", trace, deltas)]
    adaptation = report.plot_adaptation(folder / "adaptation.png", trace, None, "",
                                        report.adaptation_windows(body["events"], body["moves"]))
    images += [adaptation] if adaptation else []
    report.write_html(folder / "report.html", body, images)


def _read_json(path: Path) -> dict[str, Any]:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return {}


def _count_frames(path: Path, t0_wall: float, t1_wall: float) -> int:
    """Frames of a candump ``.log`` stamped within [t0, t1] (wall clock [s]): the gateway logs
    from its start to its stop, the scenario is the part in between."""
    n = 0
    try:
        with path.open() as fh:
            for line in fh:
                stamp = line[1:line.find(")")] if line.startswith("(") else ""
                try:
                    n += t0_wall <= float(stamp) <= t1_wall
                except ValueError:
                    continue
    except OSError:
        return 0
    return n
