"""Run metrics (DESIGN §5 metrics.json) from a per-tick trace, and the named figures that scenario
expectations bound. Times in s from the scenario start unless a name says otherwise; angles rad.

Moves are measured on the TRUE tip angle theta_t: overshoot beyond the target in % of the move,
±5 % settling time from the move start (the operator's command, so it includes the delay), and the
steady-state tip error 10 s after the move: the mean over the 1 s centred there (or the last 1 s of
a shorter rest). A mean, because gauge noise through D^alpha and the motor's stick-slip leave a
jitter of a few mrad peak-to-peak at rest (reported apart as the final ripple), while the error
the paper's claim is about is the offset (fractional creep, gauge offset leakage).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from emulator.drive import ENABLED, FAULT
from protocol.timing import TS_S
from rig.scenario import Scenario

STEADY_AFTER_S = 10.0
STEADY_WINDOW_S = 1.0
RIPPLE_FLOOR_RAD = 0.002
"""rms tip ripple at rest that is no oscillation: gauge noise through D^alpha and stick-slip
leave 4-7 mrad peak-to-peak (about 1-2 mrad rms) whatever the tuning."""
COMPLETE_SLACK_S = 0.5  # a move whose window ends this much after the recorded trace is complete
CHANGES = ("payload", "delay", "return_delay")
"""Plant and link changes the controller must identify again."""
WINDOW_EVENTS = (*CHANGES, "link_cut", "controller_restart")
ESTIMATES = {"omega": "omega_truth", "k": "k_truth", "tau": "tau_truth", "mu": "mu_truth"}
COMPANION = {"omega": "k", "tau": "mu"}  # locked together with the main estimate
IDENTIFICATION = ("omega.", "tau.", "events.relock_")
"""Figures (rig.scenario.METRICS, by prefix) of the controller's identification: skipped, with
the reason, for a controller under test that reports none (rig.runs.metrics.identifies)."""
NO_IDENTIFICATION = ("skipped: the controller under test reports no identification (no "
                     "omega_locked / tau_locked in its telemetry)")


def move_windows(scenario: Scenario, n: int) -> list[tuple[int, int, float, float, bool]]:
    """(first tick, end tick, start value, target, complete) of each move, for a trace of ``n``
    ticks. A move's own response lasts until the next move, the next event (a plant or link
    change during its rest is measured as that event's effect, not as this move's settling) or
    the scenario's end; gauge offset and drift do not end it: rejecting them over the whole rest
    is what those scenarios test. A move is complete when the trace holds its window (within
    COMPLETE_SLACK_S); a run cut short leaves the later ones incomplete."""
    out, value = [], 0.0
    last = max(round(scenario.duration_s / TS_S), n)
    starts = [round(m.at_s / TS_S) for m in scenario.moves] + [last]
    events = [round(e.at_s / TS_S) for e in scenario.events if e.kind in WINDOW_EVENTS]
    slack = round(COMPLETE_SLACK_S / TS_S)
    for i, move in enumerate(scenario.moves):
        end = min([starts[i + 1], last, *(k for k in events if k > starts[i])])
        complete = starts[i] < n and end <= n + slack
        out.append((starts[i], min(end, n), value, move.to_rad, complete))
        value = move.to_rad
    return out


def ripple_growth(trace: dict[str, np.ndarray], events: list[dict], moves: list[dict]
                  ) -> list[float | None]:
    """Per plant/link event: the tip's rms ripple about its mean over the last 1 s before the
    next move divided by that over the 1 s starting 0.5 s after the event, each counted as at
    least RIPPLE_FLOOR_RAD (> 1: an oscillation grows beyond the rest floor). Not a ratio of
    peak-to-peaks: two windows of rest jitter then differ by chance, and one stall's bump sets
    a peak; two rms values at the floor give 1."""
    t, tip = trace["t_s"], trace["theta_t_rad"]
    out = []
    for ev in (e for e in events if e["kind"] in CHANGES and t.size):
        later = [m["start_s"] for m in moves if m["start_s"] > ev["at_s"]]
        end = later[0] if later else float(t[-1])
        early = tip[(t >= ev["at_s"] + 0.5) & (t < ev["at_s"] + 1.5)]
        late = tip[(t >= end - 1.0) & (t < end)]
        if end - ev["at_s"] < 3.0 or early.size == 0 or late.size == 0:
            out.append(None)
        else:
            out.append(_floored_rms(late) / _floored_rms(early))
    return out


def _floored_rms(x: np.ndarray) -> float:
    return max(float(np.sqrt(np.mean((x - x.mean()) ** 2))), RIPPLE_FLOOR_RAD)


def motion_onset(theta_m: np.ndarray, first: int, end: int, threshold_rad: float,
                 jitter_factor: float) -> int | None:
    """First tick of [first, end) where the motor has left its rest position by more than the
    threshold, or than ``jitter_factor`` standard deviations of its jitter over the 1 s before."""
    rest = theta_m[max(0, first - round(1.0 / TS_S)):first + 1]
    level = max(threshold_rad, jitter_factor * float(np.std(rest)))
    moved = np.nonzero(np.abs(theta_m[first:end] - rest.mean()) > level)[0]
    return None if moved.size == 0 else first + int(moved[0])


def move_metrics(trace: dict[str, np.ndarray], first: int, end: int, start: float,
                 target: float) -> dict[str, float]:
    step = target - start
    tip = trace["theta_t_rad"][first:end]
    t = trace["t_s"][first:end] - trace["t_s"][first]
    sign = math.copysign(1.0, step) if step else 1.0
    overshoot = max(0.0, float(np.max(sign * (tip - target)))) / abs(step) * 100 if step else 0.0
    outside = np.nonzero(np.abs(tip - target) > 0.05 * abs(step))[0]
    settled = outside.size == 0 or outside[-1] < len(tip) - 1
    settling = float(t[outside[-1] + 1]) if outside.size and settled else (
        0.0 if settled else math.inf)
    half = round(STEADY_WINDOW_S / TS_S / 2)
    at = min(len(tip) - 1 - half, round(STEADY_AFTER_S / TS_S))
    steady = tip[max(0, at - half):at + half + 1]
    ripple_from = max(0, len(tip) - round(2.0 / TS_S))
    return {"start_s": float(trace["t_s"][first]), "target_rad": target,
            "overshoot_pct": overshoot, "settling_5pct_s": settling,
            "steady_state_error_rad": float(steady.mean() - target),
            "steady_state_at_s": float(t[at]),
            "final_ripple_rad": float(np.ptp(tip[ripple_from:])),
            "tau_truth_s": float(trace["tau_truth"][first])}


def lock_list(trace: dict[str, np.ndarray], locks: list[dict[str, Any]]) -> dict[str, list]:
    """Locks per estimate, each {at_s, value, truth, error_pct} (truth at the lock tick)."""
    out: dict[str, list] = {name: [] for name in ESTIMATES}
    for lock in locks:
        tick = int(lock["tick"])
        companion = COMPANION[lock["kind"]]
        for name, value in ((lock["kind"], lock["value"]), (companion, lock.get(companion))):
            if value is None:
                continue
            truth = float(trace[ESTIMATES[name]][min(tick, len(trace["t_s"]) - 1)])
            out[name].append({"at_s": tick * TS_S, "value": float(value), "truth": truth,
                              "error_pct": (float(value) / truth - 1) * 100})
    return out


def compute(trace: dict[str, np.ndarray], locks: list[dict[str, Any]], events: list[dict],
            scenario: Scenario, cfg: dict[str, Any],
            restarts: list[dict[str, Any]] = ()) -> dict[str, Any]:
    """The metrics.json body (without timing and bus, which the caller adds); the onset rule is
    the supervisor's (estimator.onset_threshold_lsb, supervisor.onset_jitter_factor)."""
    threshold = cfg["estimator"]["onset_threshold_lsb"] * cfg["encoder"]["lsb_rad"]
    jitter_factor = cfg["supervisor"]["onset_jitter_factor"]
    moves, incomplete = [], []
    for first, end, start, target, complete in move_windows(scenario, len(trace["t_s"])):
        if not complete:
            incomplete.append({"start_s": first * TS_S, "target_rad": target,
                               "why": "the recorded trace ends before its window"})
            continue
        moves.append(move_metrics(trace, first, end, start, target))
        onset = motion_onset(trace["theta_m_rad"], first, end, threshold, jitter_factor)
        moves[-1]["motor_onset_s"] = None if onset is None else onset * TS_S
    estimates = lock_list(trace, locks)
    body = {"scenario": scenario.name, "duration_s": scenario.duration_s, "moves": moves,
            "estimates": estimates,
            "identifies": cfg["controller"]["kind"] == "builtin" or identifies(trace),
            "events": _events(events, estimates, moves, [r["tick"] * TS_S for r in restarts]),
            "outages": outages(trace, events),
            "ripple_growth": ripple_growth(trace, events, moves)}
    if incomplete:
        body["incomplete_moves"] = incomplete
    return body


def identifies(trace: dict[str, np.ndarray]) -> bool:
    """Whether the controller under test reports its identification: any lock flag recorded
    (flexhil's always does; an external controller, or a Python one without the flags, not)."""
    for name in ("omega_locked", "tau_locked"):
        column = trace.get(name)
        if column is not None and np.isfinite(column).any():
            return True
    return False


def _events(events: list[dict], estimates: dict[str, list], moves: list[dict],
            restarts_s: list[float]) -> list[dict]:
    """Per event: when the controller restarted identification after it (detected_s), the next
    move's motor onset, and when both omega and tau had locked again (relocked_s)."""
    out = []
    for ev in events:
        later = [m for m in moves if m["start_s"] >= ev["at_s"]]
        onset = later[0]["motor_onset_s"] if later and later[0]["motor_onset_s"] else None
        relock = {name: next((lk for lk in estimates[name] if lk["at_s"] > ev["at_s"]), None)
                  for name in ("omega", "tau")}
        relocked = None if None in relock.values() else max(lk["at_s"] for lk in relock.values())
        detected = next((t for t in sorted(restarts_s) if t > ev["at_s"]), None)
        out.append({**ev, "detected_s": detected, "next_onset_s": onset, "relocked_s": relocked,
                    "relock_after_onset_s": None if relocked is None or onset is None
                    else relocked - onset,
                    "omega_error_pct": relock["omega"]["error_pct"] if relock["omega"] else None,
                    "tau_error_pct": relock["tau"]["error_pct"] if relock["tau"] else None})
    return out


OUTAGES = ("link_cut", "controller_restart")


def outages(trace: dict[str, np.ndarray], events: list[dict]) -> list[dict[str, Any]]:
    """Each link cut or controller outage: did the drive fault and hold, when did it recover."""
    t, state, theta = trace["t_s"], trace["drive_state"], trace["theta_m_rad"]
    out = []
    for ev in (e for e in events if e["kind"] in OUTAGES):
        end = ev["at_s"] + ev["value"]
        window = (t >= ev["at_s"]) & (t <= end + 2.0)
        faulted = np.nonzero(window & (state == FAULT))[0]
        since = float(t[faulted[0]]) if faulted.size else end
        back = np.nonzero((t >= max(end, since)) & (state == ENABLED))[0]
        motion = float(np.ptp(theta[faulted])) if faulted.size else None
        out.append({**ev, "end_s": end, "faulted": bool(faulted.size),
                    "fault_at_s": float(t[faulted[0]]) if faulted.size else None,
                    "recovered_after_s": float(t[back[0]] - max(end, since)) if back.size
                    else None,
                    "hold_motion_rad": motion})
    return out


def summary(metrics: dict[str, Any]) -> dict[str, float | None]:
    """The named figures of rig.scenario.METRICS that this run provides."""
    moves, est, events = metrics["moves"], metrics["estimates"], metrics["events"]
    out: dict[str, float | None] = {}
    for name in ("omega", "tau"):
        lock = est[name][0] if est[name] else None
        move = _move_of(moves, lock["at_s"]) if lock else None
        onset = move["motor_onset_s"] if move else None
        out[f"{name}.lock_after_onset_s"] = None if lock is None or onset is None else (
            lock["at_s"] - onset)
        out[f"{name}.lock_error_pct"] = None if lock is None else abs(lock["error_pct"])
    # with no identification reported, every move is made with the model the controller has
    after = _tuned_moves(moves, est, events) if metrics.get("identifies", True) else moves
    out["moves.overshoot_pct_max"] = _max(m["overshoot_pct"] for m in after)
    out["moves.overshoot_pct_all_max"] = _max(m["overshoot_pct"] for m in moves)
    out["moves.settling_excess_s_max"] = _max(m["settling_5pct_s"] - m["tau_truth_s"]
                                              for m in after)
    out["moves.steady_state_error_rad_max"] = _max(abs(m["steady_state_error_rad"])
                                                   for m in moves)
    out["moves.final_ripple_rad_max"] = _max(m["final_ripple_rad"] for m in moves)
    relevant = [e for e in events if e["kind"] in CHANGES]
    out["events.move_settling_s_max"] = _max(
        next((m["settling_5pct_s"] for m in moves if m["start_s"] >= e["at_s"]), None)
        for e in relevant)
    out["events.relock_after_onset_s_max"] = _max(e["relock_after_onset_s"] for e in relevant)
    out["events.relock_omega_error_pct_max"] = _max(abs(e["omega_error_pct"]) for e in relevant
                                                    if e["omega_error_pct"] is not None)
    out["events.relock_tau_error_pct_max"] = _max(abs(e["tau_error_pct"]) for e in relevant
                                                  if e["tau_error_pct"] is not None)
    growth = [g for g in metrics.get("ripple_growth", []) if g is not None]
    out["events.ripple_growth_max"] = max(growth) if growth else None
    cuts = metrics.get("outages", [])
    out["outage.faulted"] = float(all(c["faulted"] for c in cuts)) if cuts else None
    out["outage.recovered_after_s_max"] = _max(c["recovered_after_s"] for c in cuts)
    out["outage.hold_motion_rad_max"] = _max(c["hold_motion_rad"] for c in cuts)
    return out


def _tuned_moves(moves: list[dict], est: dict[str, list], events: list[dict]) -> list[dict]:
    """Moves made with a model identified on the present plant: after the first locks of both
    omega and tau, and with both locked again since the last plant or link event."""
    locks = sorted(lk["at_s"] for name in ("omega", "tau") for lk in est[name])
    changes = [e["at_s"] for e in events if e["kind"] in CHANGES]
    out = []
    for m in moves:
        before = [c for c in changes if c < m["start_s"]]
        since = before[-1] if before else -math.inf
        tuned = all(any(since < lk["at_s"] < m["start_s"] for lk in est[name])
                    for name in ("omega", "tau"))
        if tuned and locks:
            out.append(m)
    return out


def _move_of(moves: list[dict], at_s: float) -> dict | None:
    started = [m for m in moves if m["start_s"] <= at_s]
    return started[-1] if started else None


def _max(values) -> float | None:
    """Largest value; None when there is none, inf when one is missing (never happened)."""
    vals = list(values)
    if not vals:
        return None
    return math.inf if any(v is None for v in vals) else float(max(vals))


def check(expectations, figures: dict[str, float | None], mode: str,
          identified: bool = True) -> list[dict[str, Any]]:
    """Each expectation of ``mode`` (sil or hil) with the run's value and whether it holds; one
    whose metric this run did not compute fails, and says why. Without ``identified`` (the
    controller reports no identification) those on identification are skipped, saying so."""
    out = []
    for e in (e for e in expectations if e.applies(mode)):
        value = figures.get(e.metric)
        row = {"metric": e.metric, "op": e.op, "bound": e.bound, "value": value,
               "ok": e.holds(value)}
        if not identified and e.metric.startswith(IDENTIFICATION):
            row.update(value=None, ok=True, skipped=NO_IDENTIFICATION)
        elif value is None:
            row["why"] = ("not computed: nothing in this run to compute it from (no complete "
                          "move, lock or event of that kind)")
        out.append(row)
    return out


def verdict_mark(x: dict[str, Any]) -> str:
    """An expectation's verdict as shown: ✔ held, ✘ failed, ``skipped`` (one the controller
    under test cannot serve)."""
    return "skipped" if x.get("skipped") else ("✔" if x["ok"] else "✘")


def realtime_held(timing: dict[str, Any], cfg: dict[str, Any]) -> dict[str, Any]:
    """Whether the rig kept real time as far as the run can absorb: its clock never fell further
    behind than the link's playout lead (or the drive's watchdog, if longer). A host that stopped
    the rig for longer decided the run as much as the controller under test did."""
    worst_us = timing.get("tick_lateness_max_us")
    bound_s = max(cfg["link"]["playout_lead_s"], cfg["timing"]["watchdog_s"])
    worst_s = None if worst_us is None else worst_us * 1e-6
    return {"held": worst_s is None or worst_s <= bound_s, "tick_lateness_max_s": worst_s,
            "bound_s": bound_s}


def stall_told(realtime: dict[str, Any]) -> str | None:
    """What a run's real-time verdict (:func:`realtime_held`) says when it did not hold."""
    if realtime.get("held", True):
        return None
    return (f"host stall: the rig's clock fell {realtime['tick_lateness_max_s']:.2f} s behind "
            f"real time, more than the {realtime['bound_s']:g} s the run absorbs")
