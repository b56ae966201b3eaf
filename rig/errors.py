"""Error types of the rig, each carrying what a user needs to fix the input."""

from __future__ import annotations


class ConfigError(Exception):
    """A bad configuration value: names the file, the key path, the value and the rule."""

    def __init__(self, source: str, key: str, value: object, rule: str) -> None:
        self.source, self.key, self.value, self.rule = source, key, value, rule
        shown = "(missing)" if value is _MISSING else _show(value)
        super().__init__(f"{source}: {key} = {shown}: {rule}")


class _Missing:
    def __repr__(self) -> str:
        return "(missing)"


_MISSING = _Missing()
MISSING = _MISSING


def _show(value: object) -> str:
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)
