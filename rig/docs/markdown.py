"""Markdown pieces of the generated documents: tables, literals, ranges, hil.toml keys."""

from __future__ import annotations

import re
import tomllib
from collections.abc import Iterable, Sequence
from functools import cache
from pathlib import Path
from typing import Any

from protocol.errors import Bare
from rig import config

_TOML_LINE = re.compile(r"^\s*([A-Za-z0-9_]+)\s*=.*?\s#\s?(.*)$")
_TOML_SECTION = re.compile(r"^\s*\[([A-Za-z0-9_.]+)\]")
TYPES = {float: "number", int: "integer", str: "string", bool: "true / false"}


def table(header: Sequence[str], rows: Iterable[Sequence[Any]]) -> str:
    """A Markdown table; ``|`` in a cell is escaped, a newline becomes a space."""
    def cell(value: Any) -> str:
        return str(value).replace("|", "\\|").replace("\n", " ")

    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in rows]
    return "\n".join(lines)


def literal(value: Any) -> str:
    """A value as written in TOML, in backticks (a Bare description as it is)."""
    if isinstance(value, Bare):
        return str(value)
    if isinstance(value, bool):
        return "`true`" if value else "`false`"
    if isinstance(value, str):
        return f'`"{value}"`'
    if isinstance(value, float):
        return f"`{value:g}`"
    return f"`{value}`"


def number(value: float) -> str:
    """A number as a user reads it: whole ones in full (65535), others short (1e-05, 0.46)."""
    if float(value).is_integer() and abs(value) < 1e16:
        return str(int(value))
    return f"{value:g}"


def span(lo: float | None, hi: float | str | None) -> str:
    """A closed range as a user reads it: ``[lo, hi]``, ``>= lo``, ``<= hi`` or any number."""
    def show(v: float | str) -> str:
        return v if isinstance(v, str) else number(v)

    if lo is not None and hi is not None:
        return f"[{show(lo)}, {show(hi)}]"
    if lo is not None:
        return f">= {show(lo)}"
    if hi is not None:
        return f"<= {show(hi)}"
    return "any finite number"


def choices(names: Iterable[str]) -> str:
    """Names as TOML strings, ``|`` between (a table escapes it)."""
    return " | ".join(f'`"{name}"`' for name in names)


def rule(rule: Any) -> str:
    """A rig.config.RULES rule as a user reads it."""
    if rule is None:
        return "any"
    names = {config.POS: "> 0", config.NONNEG: ">= 0", "nonempty": "not empty",
             "identifier": "letters, digits, - or _"}
    if isinstance(rule, str):
        return names[rule]
    if isinstance(rule[0], str):
        return choices(rule)
    return span(*rule)


@cache
def defaults(path: Path) -> tuple[dict[str, Any], dict[str, str]]:
    """The values of hil.toml ``path`` (flat ``section.key``) and the comment of each key's line
    (of each section's header too) in the file."""
    flat = dict(_flatten(tomllib.loads(path.read_text())))
    notes, section = {}, ""
    for line in path.read_text().splitlines():
        head = _TOML_SECTION.match(line)
        if head:
            section = head.group(1)
            if "#" in line:
                notes[section] = line.split("#", 1)[1].strip()
            continue
        match = _TOML_LINE.match(line)
        if match:
            notes[f"{section}.{match.group(1)}"] = match.group(2).strip()
    return flat, notes


def _flatten(node: dict[str, Any], prefix: str = "") -> Iterable[tuple[str, Any]]:
    for name, value in node.items():
        if isinstance(value, dict):
            yield from _flatten(value, f"{prefix}{name}.")
        else:
            yield f"{prefix}{name}", value


def config_rows(path: Path, keys: Iterable[str]) -> list[tuple[str, str, str, str, str]]:
    """(key, type, allowed, default, meaning) of hil.toml ``keys`` (rig.config.RULES) with the
    defaults and comments of ``path``."""
    values, notes = defaults(path)
    rows = []
    for key in keys:
        kind, allowed = config.RULES[key]
        rows.append((f"`{key}`", TYPES[kind], rule(allowed), literal(values[key]),
                     notes.get(key, "")))
    return rows
