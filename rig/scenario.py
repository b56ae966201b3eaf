"""Scenario files (``scenarios/*.toml``, DESIGN §5): reference profile, timed events, expectations.

    [scenario]  name, description, duration_s
    [config]    hil.toml overrides for this scenario, "section.key" = value
    [compare]   overrides of a second run shown beside it (e.g. "smith.adaptive" = false)
    [[moves]]   at_s, to_rad, duration_s, shape = "quintic" | "ramp" | "step"   (tip reference)
    [[events]]  at_s, kind, value    kinds and value ranges: protocol.faults (``event``)
    [[expect]]  metric, op, bound, mode = "both" | "sil" | "hil"   (names: METRICS)
    [sweep]     seeds, compare; [sweep.grid] "section.key" = values   (what hil sweep runs)

Errors (ScenarioError) name the file, the key and the rule, like the configuration's.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import tomllib
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

from controller.takeover import quintic
from protocol.errors import MISSING, Bare, ConfigError, ScenarioError
from protocol.faults import EVENTS, owner
from rig import config, defaults
from rig.sweep.grid import Axis, make_axis

SCENARIO_DIR = Path("scenarios")
SHAPES = ("quintic", "ramp", "step")
OPS = ("<=", ">=", "<", ">", "==")


class Metric(NamedTuple):
    """A figure an expectation may bound: its unit, what it is, and the runs that compute it
    (MODES: an expectation on a metric its run lacks fails as not computed)."""

    unit: str
    meaning: str
    computed_in: str = "both"


METRICS = {  # the figures an expectation may bound (rig.runs.metrics computes them)
    "omega.lock_after_onset_s": Metric("s", "first omega lock, after the motor onset of its move"),
    "omega.lock_error_pct": Metric("%", "|error| of the first omega lock"),
    "tau.lock_after_onset_s": Metric("s", "first tau lock, after the motor onset of its move"),
    "tau.lock_error_pct": Metric("%", "|error| of the first tau lock (round trip)"),
    "moves.overshoot_pct_max": Metric("%", "largest overshoot of the tuned moves (made with "
                                      "omega and tau locked on the present plant)"),
    "moves.overshoot_pct_all_max": Metric("%", "largest overshoot of every move, tuned or not "
                                          "(before identification too)"),
    "moves.settling_excess_s_max": Metric("s", "largest (5 % settling time - true delay) of "
                                          "the tuned moves"),
    "events.move_settling_s_max": Metric("s", "largest settling time of the first move after "
                                         "each payload, delay or return_delay change"),
    "events.ripple_growth_max": Metric("ratio", "largest growth of the tip ripple between such "
                                       "a change and the next move (late / early rms, each at "
                                       "least the rest floor of rig.runs.metrics; <= 1: not "
                                       "growing)"),
    "moves.steady_state_error_rad_max": Metric("rad", "largest |mean tip error| over 1 s, "
                                               "10 s after a move"),
    "moves.final_ripple_rad_max": Metric("rad", "largest tip peak-to-peak over the last 2 s of "
                                         "a rest"),
    "events.relock_after_onset_s_max": Metric("s", "latest relock (omega and tau) after the "
                                              "next move's onset"),
    "events.relock_omega_error_pct_max": Metric("%", "largest |omega error| at relock"),
    "events.relock_tau_error_pct_max": Metric("%", "largest |tau error| at relock"),
    "outage.faulted": Metric("0 / 1", "1 when the drive faulted (watchdog) during every link "
                             "or controller outage"),
    "outage.recovered_after_s_max": Metric("s", "latest return to ENABLED after an outage and "
                                           "its fault"),
    "outage.hold_motion_rad_max": Metric("rad", "largest motor motion while the drive held "
                                         "after an outage"),
    "sim.realtime_factor": Metric("ratio", "simulated time / wall time", "sil"),
    "bus.lost_frames": Metric("frames", "frames lost on the bus", "hil"),
    "timing.late_ticks": Metric("ticks", "late rig ticks", "hil"),
    "safety.saturated": Metric("set points", "set points the controller clamped to the "
                               "drive's envelope"),
    "safety.implausible": Metric("set points", "set points the drive dropped as implausible "
                                 "(outside its envelope)"),
    "safety.drive_faults": Metric("faults", "times the drive faulted (watchdog, implausible "
                                  "set points, following error)"),
}


@dataclass(frozen=True)
class Move:
    """One operator tip-reference move from the present value to ``to_rad``."""

    at_s: float
    to_rad: float
    duration_s: float
    shape: str


@dataclass(frozen=True)
class Event:
    """A timed fault (protocol.faults: ``kind`` is its scenario event name)."""

    at_s: float
    kind: str
    value: float
    frame_id: int | None = None  # corrupt: the frame to corrupt


MODES = ("both", "sil", "hil")


@dataclass(frozen=True)
class Expectation:
    metric: str
    op: str
    bound: float
    mode: str = "both"

    def applies(self, mode: str) -> bool:
        return self.mode in ("both", mode)

    def holds(self, value: float | None) -> bool:
        if value is None or value != value:
            return False
        return {"<=": value <= self.bound, ">=": value >= self.bound, "<": value < self.bound,
                ">": value > self.bound, "==": value == self.bound}[self.op]


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    duration_s: float
    overrides: dict[str, Any]
    compare: dict[str, Any]
    moves: tuple[Move, ...]
    events: tuple[Event, ...] = ()
    expectations: tuple[Expectation, ...] = field(default_factory=tuple)
    path: Path | None = field(default=None, compare=False)  # the file it was read from
    sweep_axes: tuple[Axis, ...] = ()  # [sweep.grid]: what hil sweep runs without --grid
    sweep_seeds: int = 1
    sweep_compare: bool = False

    def config(self, base: dict[str, Any], extra: dict[str, Any] | None = None) -> dict[str, Any]:
        """``base`` (a loaded hil.toml) with this scenario's overrides (and ``extra``) applied."""
        import copy

        cfg = copy.deepcopy(base)
        for item in self.override_items(extra):
            config.apply_override(cfg, item)
        config.validate(cfg, f"scenario {self.name}")
        return cfg

    def with_sets(self, items: Iterable[str]) -> Scenario:
        """This scenario with ``--set KEY=VALUE`` items on top of its [config]: the command line
        wins over the scenario (in a hil run too: its processes get them last)."""
        cli = dict(config.parse_override(item) for item in items)
        return dataclasses.replace(self, overrides={**self.overrides, **cli})

    def override_items(self, extra: dict[str, Any] | None = None) -> list[str]:
        """This scenario's overrides (and ``extra``) as ``KEY=VALUE`` items, as for ``--set``."""
        merged = {**self.overrides, **(extra or {})}
        return [f"{key}={_toml(value)}" for key, value in merged.items()]

    def require_expectations(self, mode: str) -> None:
        """A run of this scenario in ``mode`` must be able to fail: ScenarioError when no
        expectation applies to it (the caller skips this for ``--no-expectations``)."""
        if not any(e.applies(mode) for e in self.expectations):
            raise ScenarioError(f"scenario {self.name}", "expect", Bare("(none)"),
                                f"no expectation for {mode}: nothing can pass or fail; add "
                                "[[expect]] bounds, or run it with --no-expectations")

    def reference(self, t_s: float) -> float:
        """Operator tip reference at ``t_s`` [rad]."""
        r = 0.0
        for move in self.moves:
            if t_s < move.at_s:
                break
            x = 1.0 if move.duration_s <= 0 else min(1.0, (t_s - move.at_s) / move.duration_s)
            r = r + (move.to_rad - r) * _shape(move.shape, x)
        return r

    def reference_samples(self, n: int, ts_s: float) -> list[float]:
        """``reference(k·ts_s)`` for k = 0 … n−1, the same numbers. Between moves (every move
        started so far complete, its x = 1 and shape 1) the value depends only on how many have
        started, so it is computed once per rest, not per sample."""
        out: list[float] = []
        moves = self.moves
        started = 0  # moves started so far (reference() reads them in this order)
        moving: list[Move] = []  # those not complete yet
        at_rest: dict[int, float] = {}  # started -> the value while all of them are complete
        for k in range(n):
            t = k * ts_s
            while started < len(moves) and t >= moves[started].at_s:
                moving.append(moves[started])
                started += 1
            if moving:
                moving = [m for m in moving
                          if m.duration_s > 0 and (t - m.at_s) / m.duration_s < 1.0]
            if moving:
                out.append(self.reference(t))
            else:
                if started not in at_rest:
                    at_rest[started] = self.reference(t)
                out.append(at_rest[started])
        return out


def _shape(shape: str, x: float) -> float:
    if shape == "step":
        return 1.0
    if shape == "ramp":
        return x
    return quintic(x)


def _toml(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    return repr(value)


def find(name_or_path: str) -> Path:
    """The scenario file for a path, or for a name: ``./scenarios/<name>.toml`` when there is
    one, else the bundled one (rig.defaults.SCENARIOS)."""
    path = Path(name_or_path)
    if path.suffix == ".toml" and path.is_file():
        return path
    for folder in (SCENARIO_DIR, defaults.SCENARIOS):
        candidate = folder / f"{name_or_path}.toml"
        if candidate.is_file():
            return candidate
    if path.suffix == ".toml":
        raise ScenarioError("scenario", "file", name_or_path, "no such file")
    raise ScenarioError("scenario", "name", name_or_path,
                        f"no such scenario (known: {', '.join(known())})")


def known() -> list[str]:
    """The scenario names that resolve: those of ./scenarios/ and the bundled ones."""
    return sorted({p.stem for folder in (SCENARIO_DIR, defaults.SCENARIOS)
                   for p in folder.glob("*.toml")})


REQUIRED = Bare("(required)")
DURATION = "duration_s"
"""A range's upper end that is the scenario's own ``duration_s``."""


@dataclass(frozen=True)
class Key:
    """One key of a scenario table: what it means, its type and unit, its rule (a number in
    [lo, hi], inclusive, ``hi = DURATION``: up to the scenario's duration; one of ``choices``;
    or as ``rule`` says, checked by :func:`load`) and its default (REQUIRED: none)."""

    meaning: str
    type: str = "number"
    unit: str = ""
    lo: float | None = None
    hi: float | str | None = None
    choices: tuple[str, ...] = ()
    default: Any = REQUIRED
    rule: str = ""


KEYS: dict[str, Key] = {
    "scenario.name": Key("names the run folder (runs/<name>-<time>/) and the reports", "string",
                         default=Bare("the file's name without .toml")),
    "scenario.description": Key("one line that reports show", "string", default=""),
    "scenario.duration_s": Key("length of the run", unit="s", lo=0.1),
    "moves.at_s": Key("when the move starts", unit="s", lo=0.0, hi=DURATION),
    "moves.to_rad": Key("tip reference at the move's end", unit="rad", lo=-3.0, hi=3.0),
    "moves.duration_s": Key("how long the move takes (0: a step)", unit="s", lo=0.0, hi=60.0,
                            default=0.4),
    "moves.shape": Key("the reference's path from the present value to to_rad", "string",
                       choices=SHAPES, default="quintic"),
    "events.at_s": Key("when the event is applied", unit="s", lo=0.0, hi=DURATION),
    "events.kind": Key("what happens", "string", rule="an event kind (protocol.faults)"),
    "events.value": Key("the event's value, in the kind's unit", rule="the kind's range"),
    "events.frame_id": Key("the frame to corrupt, e.g. 0x181", "integer",
                           default=Bare("(corrupt only, and required there)"),
                           rule="a frame id of the DBC"),
    "expect.metric": Key("what is bounded", "string", rule="a metric name (METRICS)"),
    "expect.op": Key("how the run's value must compare with bound", "string", choices=OPS),
    "expect.bound": Key("the bound, in the metric's unit"),
    "expect.mode": Key("the runs it judges: sil (hil sim), hil (hil run) or both", "string",
                       choices=MODES, default="both"),
    "sweep.grid": Key('the grid of hil sweep without --grid: one "section.key" = values per '
                      'axis, values as for --grid ("V1,V2,..." or "start:stop:count") or a '
                      "TOML array", "table", default=Bare("(none: hil sweep needs --grid)"),
                      rule="any hil.toml key but the seeds, or moves.scale (every move's target "
                           "times this, in [0.01, 6])"),
    "sweep.seeds": Key("seeds per cell without --seeds (seed k adds k to gauge.seed and "
                       "link.seed)", "integer", lo=1, hi=1000, default=1),
    "sweep.compare": Key("hil sweep without --compare runs the [compare] variant too (adaptation "
                         "off when there is no [compare])", "boolean", default=False),
}
"""Every key of the scenario tables (``table.key``), as validated by :func:`load`."""
TABLES: dict[str, tuple[str, ...] | None] = {
    table: tuple(k.partition(".")[2] for k in KEYS if k.startswith(table + ".")) or None
    for table in ("scenario", "config", "compare", "moves", "events", "expect", "sweep")}
"""The tables of a scenario file and their keys (KEYS; None: hil.toml keys, rig.config.RULES);
anything else is an error."""
ARRAYS = ("moves", "events", "expect")
TABLE = Bare("(table)")


def load(name_or_path: str) -> Scenario:
    """Parse and validate a scenario file (strictly: an unknown table or key is an error)."""
    path = find(name_or_path)
    src = path.name
    try:
        data = tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise ScenarioError(src, "(file)", str(path), f"not valid TOML: {err}") from None
    _check_layout(src, data)
    head = data.get("scenario", {})
    duration = _field(src, "scenario", head, "scenario.duration_s")
    moves = tuple(_move(src, i, m, duration) for i, m in enumerate(data.get("moves", [])))
    events = tuple(_event(src, i, e, duration) for i, e in enumerate(data.get("events", [])))
    expectations = tuple(_expect(src, i, e) for i, e in enumerate(data.get("expect", [])))
    sweep = data.get("sweep", {})
    return Scenario(name=head.get("name", path.stem), description=head.get("description", ""),
                    duration_s=duration, overrides=dict(data.get("config", {})),
                    compare=dict(data.get("compare", {})), moves=moves, events=events,
                    expectations=expectations, path=path.resolve(),
                    sweep_axes=_sweep_axes(src, sweep.get("grid", {})),
                    sweep_seeds=_count(src, "sweep.seeds", _field(src, "sweep", sweep,
                                                                  "sweep.seeds")),
                    sweep_compare=_flag(src, "sweep.compare", sweep.get("compare", False)))


def _sweep_axes(src: str, grid: Any) -> tuple[Axis, ...]:
    """[sweep.grid] as axes (each checked as --grid checks it)."""
    if not isinstance(grid, dict):
        raise ScenarioError(src, "sweep.grid", grid, 'must be a table: [sweep.grid] then '
                            '"section.key" = values')
    axes = []
    for key, values in grid.items():
        try:
            axes.append(make_axis(key, values, src))
        except ConfigError as err:
            raise ScenarioError(src, f"sweep.grid.{key}", err.value, err.rule) from None
    return tuple(axes)


def _count(src: str, key: str, value: float) -> int:
    if not value.is_integer():
        raise ScenarioError(src, key, value, "must be an integer")
    return int(value)


def _flag(src: str, key: str, value: Any) -> bool:
    if not isinstance(value, bool):
        raise ScenarioError(src, key, value, "must be true or false")
    return value


def _check_layout(src: str, data: dict[str, Any]) -> None:
    """Only TABLES, each with its own keys; [[moves]], [[events]] and [[expect]] are arrays."""
    for table, body in data.items():
        if table not in TABLES:
            raise ScenarioError(src, table, TABLE, "unknown table" + _hint(table, TABLES))
        rows = body if table in ARRAYS else [body]
        if not isinstance(body, list if table in ARRAYS else dict) or not all(
                isinstance(row, dict) for row in rows):
            form = f"[[{table}]]" if table in ARRAYS else f"[{table}]"
            raise ScenarioError(src, table, TABLE, f"must be written {form}")
        allowed = TABLES[table] or config.RULES
        for i, row in enumerate(rows):
            for key, value in row.items():
                if key not in allowed:
                    where = f"{table}[{i}].{key}" if table in ARRAYS else f"{table}.{key}"
                    raise ScenarioError(src, where, value, "unknown key" + _hint(key, allowed))


def _hint(name: str, known: Any) -> str:
    close = difflib.get_close_matches(name, list(known), n=1)
    return f" (did you mean {close[0]}?)" if close else ""


def _number(src: str, key: str, value: Any, lo: float | None = None,
            hi: float | None = None) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ScenarioError(src, key, MISSING if value is None else value, "must be a number")
    if not math.isfinite(value):
        raise ScenarioError(src, key, value, "must be a finite number")
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        raise ScenarioError(src, key, value, f"must be in [{lo:g}, {hi:g}]" if hi is not None
                          else f"must be >= {lo:g}")
    return float(value)


def _field(src: str, where: str, row: dict[str, Any], spec: str,
           duration: float = math.inf) -> float:
    """The number of ``row`` for key ``spec`` of KEYS (its default when absent) in its range."""
    key, name = KEYS[spec], spec.partition(".")[2]
    hi = duration if key.hi == DURATION else key.hi
    value = row.get(name, None if key.default is REQUIRED else key.default)
    return _number(src, f"{where}.{name}", value, key.lo, hi)


def _move(src: str, i: int, m: dict[str, Any], duration: float) -> Move:
    key = f"moves[{i}]"
    shape = m.get("shape", KEYS["moves.shape"].default)
    if shape not in SHAPES:
        raise ScenarioError(src, f"{key}.shape", shape, "must be one of " + ", ".join(SHAPES))
    return Move(at_s=_field(src, key, m, "moves.at_s", duration),
                to_rad=_field(src, key, m, "moves.to_rad"),
                duration_s=_field(src, key, m, "moves.duration_s"), shape=shape)


def _event(src: str, i: int, e: dict[str, Any], duration: float) -> Event:
    key = f"events[{i}]"
    kind = e.get("kind")
    fault = EVENTS.get(kind)
    if fault is None:
        raise ScenarioError(src, f"{key}.kind", kind, "must be one of " + ", ".join(EVENTS))
    value = _number(src, f"{key}.value", e.get("value"))
    problem = fault.problem(value)
    if problem:
        raise ScenarioError(src, f"{key}.value", value, f"{fault.field} {problem}")
    frame_id = e.get("frame_id")
    if (frame_id is None) != (fault.name != "corrupt"):
        raise ScenarioError(src, f"{key}.frame_id", MISSING if frame_id is None else frame_id,
                            "a corrupt event needs one (e.g. 0x181), no other event takes it")
    if frame_id is not None:
        try:
            owner("corrupt", frame_id)
        except (KeyError, TypeError):
            raise ScenarioError(src, f"{key}.frame_id", frame_id,
                                "must be a frame id of the DBC") from None
    return Event(at_s=_field(src, key, e, "events.at_s", duration), kind=kind,
                 value=value, frame_id=frame_id)


def _expect(src: str, i: int, e: dict[str, Any]) -> Expectation:
    key = f"expect[{i}]"
    metric, op = e.get("metric"), e.get("op")
    if metric not in METRICS:
        raise ScenarioError(src, f"{key}.metric", metric,
                            "unknown metric (see rig.scenario.METRICS)" + _hint(metric, METRICS))
    if op not in OPS:
        raise ScenarioError(src, f"{key}.op", op, "must be one of " + ", ".join(OPS))
    mode = e.get("mode", KEYS["expect.mode"].default)
    if mode not in MODES:
        raise ScenarioError(src, f"{key}.mode", mode, "must be one of " + ", ".join(MODES))
    return Expectation(metric=metric, op=op, bound=_number(src, f"{key}.bound", e.get("bound")),
                       mode=mode)
