"""The grid of a sweep (``hil sweep --grid``, a scenario's ``[sweep.grid]``): its axes, and the
cells they span, each with the seed and variant it runs with.

An axis is ``KEY=V1,V2,…`` (TOML values: numbers, booleans, strings) or ``KEY=start:stop:count``
(``count`` values evenly spaced from ``start`` to ``stop``, both included); in a scenario file the
values may also be a TOML array. KEY is any hil.toml key (rig.config.RULES) or a key of the
scenario (SCENARIO_AXES). A cell is one value
of every axis; its seed index ``s`` adds ``s`` to every generator seed (SEED_KEYS), so seed 0 is
the configuration as given and a cell is deterministic.
"""

from __future__ import annotations

import difflib
import hashlib
import itertools
import json
from dataclasses import dataclass
from typing import Any

from protocol.errors import ConfigError
from rig import config

SCENARIO_AXES = {"moves.scale": (0.01, 6.0)}
"""Grid keys of the scenario rather than of hil.toml, and their range: ``moves.scale`` multiplies
every move's target (the move amplitude), within the scenario's ±3 rad."""
SEED_KEYS = ("gauge.seed", "link.seed")
"""The generator seeds of a SIL run (gauge noise; link jitter and loss)."""
MAX_RANGE_COUNT = 1000
RANGE_DIGITS = 12  # range values are rounded to this many decimals (0.1 + 0.2 reads 0.3)


@dataclass(frozen=True)
class Axis:
    """One grid key and the values it takes, in order."""

    key: str
    values: tuple[Any, ...]

    @property
    def numeric(self) -> bool:
        return all(isinstance(v, int | float) and not isinstance(v, bool) for v in self.values)


def parse_axis(item: str, source: str = "--grid") -> Axis:
    """``KEY=V1,V2,…`` or ``KEY=start:stop:count`` as an :class:`Axis` (ConfigError naming
    ``source`` and the key otherwise)."""
    key, sep, text = item.partition("=")
    key, text = key.strip(), text.strip()
    if not sep or not key or not text:
        raise ConfigError(source, item, text, "expected KEY=V1,V2,... or KEY=start:stop:count, "
                          "e.g. plant.payload_kg=0.02:0.15:6")
    return make_axis(key, text, source)


def make_axis(key: str, values: Any, source: str) -> Axis:
    """An axis for ``key`` from a spec string (as :func:`parse_axis`) or a list of values."""
    _check_key(key, source)
    if isinstance(values, list):
        parsed = tuple(values)
    elif isinstance(values, str) and values.count(":") == 2 and "," not in values:
        parsed = _range(key, values, source)
    elif isinstance(values, str) and all(v.strip() for v in values.split(",")):
        parsed = tuple(config.parse_value(v.strip()) for v in values.split(","))
    else:
        parsed = () if isinstance(values, str) else (values,)
    if not parsed:
        raise ConfigError(source, key, values, "needs at least one value (V1,V2,...)")
    if len(set(map(repr, parsed))) != len(parsed):
        raise ConfigError(source, key, values, "lists a value twice")
    return Axis(key, parsed)


def _check_key(key: str, source: str) -> None:
    if key not in config.RULES and key not in SCENARIO_AXES:
        close = difflib.get_close_matches(key, list(config.RULES), n=1)
        hint = f" (did you mean {close[0]}?)" if close else " (any key of hil.toml)"
        raise ConfigError(source, key, "", "unknown key" + hint)
    if key in SEED_KEYS:
        raise ConfigError(source, key, "", "a seed is swept with --seeds N (seed k adds k to "
                          + " and ".join(SEED_KEYS) + ")")


def _range(key: str, text: str, source: str) -> tuple[float, ...]:
    """``start:stop:count`` as ``count`` evenly spaced values, both ends included."""
    start, stop, count = (config.parse_value(p.strip()) for p in text.split(":"))
    if not all(isinstance(v, int | float) and not isinstance(v, bool) for v in (start, stop)):
        raise ConfigError(source, key, text, "start and stop of start:stop:count must be numbers")
    if not isinstance(count, int) or isinstance(count, bool) or not 1 <= count <= MAX_RANGE_COUNT:
        raise ConfigError(source, key, text,
                          f"count of start:stop:count must be an integer in [1, {MAX_RANGE_COUNT}]")
    if count == 1:
        return (float(start),)
    if start == stop:
        raise ConfigError(source, key, text, "start and stop of start:stop:count are equal: "
                          "give count 1 for one value")
    step = (stop - start) / (count - 1)
    return tuple(round(start + i * step, RANGE_DIGITS) for i in range(count))


@dataclass(frozen=True)
class Cell:
    """One run of a sweep: a value of every axis, a seed index and a variant (``main``, or
    ``compare``: with the comparison's overrides on top)."""

    values: tuple[tuple[str, Any], ...]  # (key, value) per axis, in axis order
    seed: int
    variant: str = "main"

    def overrides(self, base: dict[str, Any], compare: dict[str, Any]) -> dict[str, Any]:
        """The hil.toml overrides of this cell: its grid values, the comparison's (variant
        ``compare``) and its seeds, offset from those of ``base`` (the scenario's config)."""
        out = {k: v for k, v in self.values if k not in SCENARIO_AXES}
        if self.variant == "compare":
            out.update(compare)
        for key in SEED_KEYS:
            section, leaf = key.split(".")
            out[key] = base[section][leaf] + self.seed
        return out


def cells(axes: list[Axis], seeds: int, compare: bool) -> list[Cell]:
    """Every cell of the grid, in order: the last axis fastest, then seed, then variant."""
    keys = [a.key for a in axes]
    if len(set(keys)) != len(keys):
        dup = next(k for k in keys if keys.count(k) > 1)
        raise ConfigError("--grid", dup, "", "is given twice")
    variants = ("main", "compare") if compare else ("main",)
    out = []
    for combo in itertools.product(*(a.values for a in axes)):
        for seed in range(seeds):
            for variant in variants:
                out.append(Cell(tuple(zip(keys, combo, strict=True)), seed, variant))
    return out


def cell_id(scenario_text: str, cfg: dict[str, Any], cell: Cell) -> str:
    """A digest of everything a cell's result depends on but the code: the scenario file, the
    cell's effective configuration, its seed and variant (a rerun reuses rows with its id)."""
    doc = json.dumps({"scenario": scenario_text, "config": cfg, "seed": cell.seed,
                      "variant": cell.variant, "values": cell.values}, sort_keys=True,
                     default=str)
    return hashlib.sha256(doc.encode()).hexdigest()[:16]
