"""Run reports: figures like the paper's (SVG, rig.records.svgplot) and a one-page report.html
(DESIGN §5).

Figures: tip response; estimates against truth (Fig. 5); sentinels (Fig. 6); adaptation around each
event (Figs. 9-10), each with the comparison run (e.g. adaptation off) beside it when there is one.
"""

from __future__ import annotations

import shlex
from pathlib import Path
from typing import Any

import numpy as np

from rig.records import jsondoc, logs
from rig.records import trace as tracefile
from rig.records.buslog import BUS_LOG
from rig.records.html import REPORT, write_page
from rig.records.html import e as _e
from rig.records.html import figure as _figure
from rig.records.html import href as _href
from rig.records.html import table as _table
from rig.records.svgplot import SUFFIX, Figure
from rig.runs.metrics import CHANGES, verdict_mark

Trace = dict[str, np.ndarray]
FOLDER_FILES = (tracefile.TRACE, tracefile.COMPARISON_TRACE, jsondoc.METRICS, logs.EVALUATE_LOG,
                "run.json", "config.toml", "scenario.toml", "version.json")
"""The files of a run folder the report links first (rig.runs.pipeline, rig.runs.folder)."""
SCREEN_POINTS = 2000
"""Samples a trace keeps on a figure (about two per pixel column of a 10-inch figure at 90 dpi):
a run's 25 000 ticks drawn one by one show nothing more."""


def screen(t: np.ndarray, *ys: np.ndarray, points: int = SCREEN_POINTS) -> tuple[np.ndarray, ...]:
    """``t`` and each ``y`` cut to about ``points`` samples for a plot: each of points/2 equal
    runs of samples gives its first and last time, with the min and the max of each y there
    (nan only where all are), so that every peak of a ringing trace stays on the figure.
    Shorter traces are returned as they are."""
    n = len(t)
    if n <= points:
        return (t, *ys)
    runs = points // 2
    edges = np.linspace(0, n, runs + 1).astype(int)
    starts = edges[:-1]
    t_out = np.repeat(t[starts], 2)
    t_out[1::2] = t[np.minimum(edges[1:] - 1, n - 1)]
    out = [t_out]
    for y in ys:
        lo = np.fmin.reduceat(y, starts)
        hi = np.fmax.reduceat(y, starts)
        pair = np.empty(2 * runs)
        pair[0::2], pair[1::2] = lo, hi
        out.append(pair)
    return tuple(out)


def plot_tip(path: Path, trace: Trace, other: Trace | None, other_label: str,
             outages: list[dict[str, Any]] = ()) -> Path:
    fig = Figure(10, 4.5)
    ax = fig.grid[0][0]
    for i, cut in enumerate(outages):
        ax.span(cut["at_s"], cut["end_s"], "tab:red", 0.15,
                label="link / controller outage" if i == 0 else None)
        if cut.get("fault_at_s") is not None:
            ax.vline(cut["fault_at_s"], "tab:red", dash=":",
                     label="drive watchdog fault" if i == 0 else None)
    t, r, theta_m, estimate, tip = screen(trace["t_s"], trace["reference_rad"],
                                          trace["theta_m_rad"], trace["tip_estimate_rad"],
                                          trace["theta_t_rad"])
    ax.plot(t, r, "k", 1, "--", label="reference r")
    ax.plot(t, theta_m, "0.6", 0.8, label="motor θm")
    ax.plot(t, estimate, "tab:orange", 0.8, label="tip estimate")
    ax.plot(t, tip, "tab:blue", 1.3, label="tip θt (truth)")
    if other is not None:
        ax.plot(*screen(other["t_s"], other["theta_t_rad"]), "tab:red", 1, alpha=0.8,
                label=f"tip θt, {other_label}")
    ax.set(xlabel="t [s]", ylabel="angle [rad]", title="Tip response")
    return fig.save(path)


def plot_estimates(path: Path, trace: Trace) -> Path:
    fig = Figure(10, 6, rows=2, sharex=True)
    a1, a2 = fig.grid[0][0], fig.grid[1][0]
    t, omega, omega_hat, tau, tau_hat = screen(trace["t_s"], trace["omega_truth"],
                                               trace["omega_hat"], trace["tau_truth"],
                                               trace["tau_hat"])
    a1.plot(t, omega, "k", 1, "--", label="ω truth")
    a1.plot(t, omega_hat, "tab:blue", 1.5, label="ω̂ in use")
    a1.set(ylabel="ω [rad/s]", title="Estimates against truth (cf. Fig. 5)")
    a2.plot(t, tau, "k", 1, "--", label="τ truth (round trip)")
    a2.plot(t, tau_hat, "tab:green", 1.5, label="τ̂ in use")
    a2.set(xlabel="t [s]", ylabel="τ [s]")
    return fig.save(path)


def plot_sentinels(path: Path, trace: Trace, deltas: tuple[float, float]) -> Path:
    fig = Figure(10, 4)
    ax = fig.grid[0][0]
    ax.log_y = True
    t, omega_ratio, tau_ratio = screen(trace["t_s"], trace["omega_ratio"], trace["tau_ratio"])
    ax.plot(t, omega_ratio, "tab:blue", 0.8, label="ω sentinel S/|Z|")
    ax.plot(t, tau_ratio, "tab:green", 0.8, label="τ sentinel S/|Z|")
    ax.hline(deltas[0], "tab:blue", dash=":", label=f"δω = {deltas[0]:g}")
    ax.hline(deltas[1], "tab:green", 0.8, "--", label=f"δτ = {deltas[1]:g}")
    ax.set(xlabel="t [s]", ylabel="S/|Z|", title="Sentinels (cf. Fig. 6)")
    return fig.save(path)


def adaptation_windows(events: list[dict[str, Any]], moves: list[dict[str, Any]]
                       ) -> list[dict[str, Any]]:
    """What the adaptation figure centres on: each payload change and delay jump; in a scenario
    without them (paper-nominal), each move, where the estimators identify and retune."""
    changes = [e for e in events if e["kind"] in CHANGES]
    return changes or [{"at_s": m["start_s"], "kind": "move", "value": m["target_rad"]}
                       for m in moves]


def plot_adaptation(path: Path, trace: Trace, other: Trace | None, other_label: str,
                    events: list[dict[str, Any]]) -> Path | None:
    if not events:
        return None
    fig = Figure(6 * len(events), 6, rows=2, cols=len(events))
    fig.title = "Adaptation around each event, or each move without events (cf. Figs. 9-10)"
    t = trace["t_s"]
    half = SCREEN_POINTS // 2
    for i, ev in enumerate(events):
        window = (t >= ev["at_s"] - 1) & (t <= ev["at_s"] + 12)
        top, bottom = fig.grid[0][i], fig.grid[1][i]
        tw, r, tip = screen(t[window], trace["reference_rad"][window],
                            trace["theta_t_rad"][window], points=half)
        top.plot(tw, r, "k", 1, "--", label="r")
        top.plot(tw, tip, "tab:blue", 1.5, label="θt adaptive")
        if other is not None:
            top.plot(*screen(t[window], other["theta_t_rad"][window], points=half),
                     "tab:red", 1, label=f"θt {other_label}")
        top.vline(ev["at_s"], "0.5", dash=":")
        unit = " rad" if ev["kind"] == "move" else ""
        top.set(title=f"{ev['kind']} → {ev['value']:g}{unit} at {ev['at_s']:.1f} s",
                ylabel="tip [rad]")
        key, truth = ("omega_hat", "omega_truth") if ev["kind"] == "payload" else (
            "tau_hat", "tau_truth")
        tw, true, used = screen(t[window], trace[truth][window], trace[key][window],
                                points=half)
        bottom.plot(tw, true, "k", 1, "--", label="truth")
        bottom.plot(tw, used, "tab:green", 1.5, label=f"{key} in use")
        bottom.set(xlabel="t [s]", ylabel=key)
    return fig.save(path)


def write_report(folder: Path, body: dict[str, Any], trace: Trace, cfg: dict[str, Any],
                 other: Trace | None = None, other_label: str = "") -> Path:
    """The figures of a run (SIL or HIL) and the report.html that embeds them; ``other`` is the
    comparison run's trace, drawn beside it."""
    deltas = (cfg["sentinel"]["omega"]["delta"], cfg["sentinel"]["tau"]["delta"])
    images = [plot_tip(folder / f"tip{SUFFIX}", trace, other, other_label, body.get("outages", [])),
              plot_estimates(folder / f"estimates{SUFFIX}", trace),
              plot_sentinels(folder / f"sentinels{SUFFIX}", trace, deltas)]
    adaptation = plot_adaptation(folder / f"adaptation{SUFFIX}", trace, other, other_label,
                                 adaptation_windows(body["events"], body["moves"]))
    images += [adaptation] if adaptation else []
    return write_html(folder / REPORT, body, images)


def write_html(path: Path, metrics: dict[str, Any], images: list[Path]) -> Path:
    """report.html, self-contained (kept alone, e.g. as a CI artifact, it still shows all): the
    verdict, the tip figure, expectations, moves, locks, events, timing, the other figures, each
    embedded as a ``data:`` URI; links to the files beside it; the configuration and version that
    ran (``config.toml``, ``version.json`` of the folder)."""
    m = metrics
    verdict = "PASSED" if m.get("passed") else "FAILED"
    if m.get("cut_short"):
        verdict = "INCOMPLETE — RUN CUT SHORT, figures cover what was recorded"
    figures = sorted(images, key=lambda p: p.stem != "tip")  # the tip response first
    folder = path.parent
    parts = [f"<h1>{_e(m['scenario'])} ({_e(m.get('mode', ''))}): {verdict}</h1>",
             f"<p>{_e(m.get('description', ''))}</p>",
             f"<p><b>Cut short:</b> {_e(m['reason'])}</p>" if m.get("reason") else "",
             *map(_figure, figures[:1]), *_tables(m), *map(_figure, figures[1:]),
             _files(folder, path), _configuration(folder), _version(folder)]
    return write_page(path, m["scenario"], parts)


def _tables(m: dict[str, Any]) -> list[str]:
    """The run's figures as HTML tables: expectations, moves, locks, events, outages, timing,
    bus, safety envelope, comparison run."""
    parts = [_table("Expectations", ["metric", "op", "bound", "value", "ok"],
                    [[x["metric"], x["op"], x["bound"], x["value"],
                      verdict_mark(x)]
                     for x in m.get("expectations", [])]),
             _table("Moves (true tip angle)", ["start [s]", "target [rad]", "motor onset [s]",
                                               "overshoot [%]", "settling 5 % [s]",
                                               "error at 10 s [rad]"],
                    [[x["start_s"], x["target_rad"], x["motor_onset_s"], x["overshoot_pct"],
                      x["settling_5pct_s"], x["steady_state_error_rad"]] for x in m["moves"]]),
             _table("Moves not completed (not scored)", ["start [s]", "target [rad]", "why"],
                    [[x["start_s"], x["target_rad"], x["why"]]
                     for x in m.get("incomplete_moves", [])]) if m.get("incomplete_moves")
             else "",
             _table("Locks", ["estimate", "at [s]", "value", "truth", "error [%]"],
                    [[name, x["at_s"], x["value"], x["truth"], x["error_pct"]]
                     for name, locks in m["estimates"].items() for x in locks]),
             _table("Events", ["at [s]", "kind", "value", "detected [s]", "next onset [s]",
                               "relocked [s]"],
                    [[x["at_s"], x["kind"], x["value"], x["detected_s"], x.get("next_onset_s"),
                      x["relocked_s"]] for x in m["events"]]),
             _table("Outages (link cut, controller restart)",
                    ["at [s]", "kind", "length [s]", "drive faulted", "fault at [s]",
                     "re-enabled after [s]", "motion while held [rad]"],
                    [[x["at_s"], x["kind"], x["value"], x["faulted"], x["fault_at_s"],
                      x["recovered_after_s"], x["hold_motion_rad"]]
                     for x in m.get("outages", [])]),
             _table("Timing", ["figure", "value"], [[k, v] for k, v in m["timing"].items()])]
    if m.get("bus"):
        parts.append(_table("Bus", ["figure", "value"], [[k, v] for k, v in m["bus"].items()]))
    if m.get("safety"):
        parts.append(_table("Safety envelope (set points)", ["figure", "value"],
                            [["clamped by the controller", m["safety"].get("saturated")],
                             ["dropped by the drive", m["safety"].get("implausible")],
                             ["drive faults", m["safety"].get("drive_faults")]]))
    if m.get("comparison"):
        c = m["comparison"]
        parts.append(_table(f"Comparison run: {_e(c['label'])}", ["figure", "this run",
                                                                   "comparison"],
                            [[k, m["summary"].get(k), v] for k, v in c["summary"].items()]))
    return parts


def _files(folder: Path, report: Path) -> str:
    """Links to the files of the run folder: the usual ones first, then the others (the bus
    log, the processes' records and logs, the figures)."""
    present = sorted(p.relative_to(folder).as_posix() for p in folder.rglob("*")
                     if p.is_file() and p != report)
    bus_log = Path(jsondoc.read(folder / "run.json").get("bus_log") or BUS_LOG).name
    first = [name for name in (*FOLDER_FILES, bus_log) if name in present]
    names = first + [name for name in present if name not in first]
    if not names:
        return ""
    items = "".join(f'<li><a href="{_href(name)}">{_e(name)}</a></li>' for name in names)
    return f"<h2>Files of this run</h2><ul>{items}</ul>"


def _configuration(folder: Path) -> str:
    """The effective configuration that ran (``config.toml``, its secrets already hidden by
    rig.runs.folder.describe), folded."""
    path = folder / "config.toml"
    if not path.is_file():
        return ""
    return (f"<h2>Configuration</h2><details><summary>config.toml (after --set and the "
            f"scenario's [config])</summary><pre>{_e(path.read_text())}</pre>"
            "</details>")


def _version(folder: Path) -> str:
    """What ran (``version.json``): flexhil's version and commit, Python, the command line."""
    v = jsondoc.read(folder / "version.json")
    if not v:
        return ""
    rows = [["flexhil", v.get("flexhil")], ["git commit", v.get("git_commit")],
            ["python", v.get("python")], ["platform", v.get("platform")],
            ["per-tick modules", v.get("modules")],
            ["command", shlex.join(v.get("command") or [])],
            *[[name, version] for name, version in (v.get("packages") or {}).items()]]
    return _table("Version", ["what", "version"], rows)
