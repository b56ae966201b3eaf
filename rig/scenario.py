"""Scenario files (``scenarios/*.toml``, DESIGN §5): reference profile, timed events, expectations.

    [scenario]  name, description, duration_s
    [config]    hil.toml overrides for this scenario, "section.key" = value
    [compare]   overrides of a second run shown beside it (e.g. "smith.adaptive" = false)
    [[moves]]   at_s, to_rad, duration_s, shape = "quintic" | "ramp" | "step"   (tip reference)
    [[events]]  at_s, kind, value    kinds: EVENT_KINDS
    [[expect]]  metric, op, bound, mode = "both" | "sil" | "hil"   (names: rig.metrics.METRICS)

Errors name the file, the key and the rule, like the configuration's.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rig import config
from rig.errors import ConfigError

SCENARIO_DIR = Path("scenarios")
SHAPES = ("quintic", "ramp", "step")
EVENT_KINDS = {
    "payload": "tip mass [kg]",
    "delay": "forward link delay [s]",
    "gauge_offset": "gauge offset [N·m]",
    "gauge_drift": "gauge offset drift [N·m/s]",
    "link_cut": "link cut-off duration [s]",
    "controller_restart": "controller down time [s]",
}
OPS = ("<=", ">=", "<", ">", "==")


@dataclass(frozen=True)
class Move:
    """One operator tip-reference move from the present value to ``to_rad``."""

    at_s: float
    to_rad: float
    duration_s: float
    shape: str


@dataclass(frozen=True)
class Event:
    at_s: float
    kind: str
    value: float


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

    def config(self, base: dict[str, Any], extra: dict[str, Any] | None = None) -> dict[str, Any]:
        """``base`` (a loaded hil.toml) with this scenario's overrides (and ``extra``) applied."""
        import copy

        cfg = copy.deepcopy(base)
        for item in self.override_items(extra):
            config.apply_override(cfg, item)
        config.validate(cfg, f"scenario {self.name}")
        return cfg

    def override_items(self, extra: dict[str, Any] | None = None) -> list[str]:
        """This scenario's overrides (and ``extra``) as ``KEY=VALUE`` items, as for ``--set``."""
        merged = {**self.overrides, **(extra or {})}
        return [f"{key}={_toml(value)}" for key, value in merged.items()]

    def reference(self, t_s: float) -> float:
        """Operator tip reference at ``t_s`` [rad]."""
        r = 0.0
        for move in self.moves:
            if t_s < move.at_s:
                break
            x = 1.0 if move.duration_s <= 0 else min(1.0, (t_s - move.at_s) / move.duration_s)
            r = r + (move.to_rad - r) * _shape(move.shape, x)
        return r


def _shape(shape: str, x: float) -> float:
    if shape == "step":
        return 1.0
    if shape == "ramp":
        return x
    return x**3 * (10 - 15 * x + 6 * x * x)


def _toml(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    return repr(value)


def find(name_or_path: str) -> Path:
    """The scenario file for a name (``scenarios/<name>.toml``) or a path."""
    path = Path(name_or_path)
    if path.suffix == ".toml" and path.is_file():
        return path
    candidate = SCENARIO_DIR / f"{name_or_path}.toml"
    if candidate.is_file():
        return candidate
    known = ", ".join(sorted(p.stem for p in SCENARIO_DIR.glob("*.toml")))
    raise ConfigError("scenario", "name", name_or_path, f"no such scenario (known: {known})")


def load(name_or_path: str) -> Scenario:
    """Parse and validate a scenario file."""
    path = find(name_or_path)
    src = path.name
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(src, "(file)", str(path), f"not valid TOML: {err}") from None
    head = data.get("scenario", {})
    duration = _number(src, "scenario.duration_s", head.get("duration_s"), lo=0.1)
    moves = tuple(_move(src, i, m, duration) for i, m in enumerate(data.get("moves", [])))
    events = tuple(_event(src, i, e, duration) for i, e in enumerate(data.get("events", [])))
    expectations = tuple(_expect(src, i, e) for i, e in enumerate(data.get("expect", [])))
    for section in ("config", "compare"):
        for key in data.get(section, {}):
            if key not in config.RULES:
                raise ConfigError(src, f"{section}.{key}", data[section][key], "unknown key")
    return Scenario(name=head.get("name", path.stem), description=head.get("description", ""),
                    duration_s=duration, overrides=dict(data.get("config", {})),
                    compare=dict(data.get("compare", {})), moves=moves, events=events,
                    expectations=expectations)


def _number(src: str, key: str, value: Any, lo: float | None = None,
            hi: float | None = None) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(src, key, "(missing)" if value is None else value, "must be a number")
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        raise ConfigError(src, key, value, f"must be in [{lo:g}, {hi:g}]" if hi is not None
                          else f"must be >= {lo:g}")
    return float(value)


def _move(src: str, i: int, m: dict[str, Any], duration: float) -> Move:
    key = f"moves[{i}]"
    shape = m.get("shape", "quintic")
    if shape not in SHAPES:
        raise ConfigError(src, f"{key}.shape", shape, "must be one of " + ", ".join(SHAPES))
    return Move(at_s=_number(src, f"{key}.at_s", m.get("at_s"), 0.0, duration),
                to_rad=_number(src, f"{key}.to_rad", m.get("to_rad"), -3.0, 3.0),
                duration_s=_number(src, f"{key}.duration_s", m.get("duration_s", 0.4), 0.0, 60.0),
                shape=shape)


def _event(src: str, i: int, e: dict[str, Any], duration: float) -> Event:
    key = f"events[{i}]"
    kind = e.get("kind")
    if kind not in EVENT_KINDS:
        raise ConfigError(src, f"{key}.kind", kind, "must be one of " + ", ".join(EVENT_KINDS))
    return Event(at_s=_number(src, f"{key}.at_s", e.get("at_s"), 0.0, duration), kind=kind,
                 value=_number(src, f"{key}.value", e.get("value")))


def _expect(src: str, i: int, e: dict[str, Any]) -> Expectation:
    from rig.runs.metrics import METRICS

    key = f"expect[{i}]"
    metric, op = e.get("metric"), e.get("op")
    if metric not in METRICS:
        raise ConfigError(src, f"{key}.metric", metric, "unknown metric (see rig/metrics.py)")
    if op not in OPS:
        raise ConfigError(src, f"{key}.op", op, "must be one of " + ", ".join(OPS))
    mode = e.get("mode", "both")
    if mode not in MODES:
        raise ConfigError(src, f"{key}.mode", mode, "must be one of " + ", ".join(MODES))
    return Expectation(metric=metric, op=op, bound=_number(src, f"{key}.bound", e.get("bound")),
                       mode=mode)
