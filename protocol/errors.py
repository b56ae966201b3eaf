"""flexhil's errors: one base, caught once by the ``hil`` command (rig.cli.main), whose message is
the one line a user reads, naming the file or option, the key or field, the value and the rule.

``exit_code`` is what ``hil`` exits with: 2 for bad input (configuration, scenario, input file or
value), 1 when the rig cannot be reached or does not answer.
"""

from __future__ import annotations


class HilError(Exception):
    """Base of the errors a user can act on; the message is one line."""

    exit_code = 2


class ConfigError(HilError):
    """A bad configuration value: names the source (file or option), the key path, the value and
    the rule, e.g. ``hil.toml: plant.payload_kg = -1: must be in [0.001, 10]``."""

    def __init__(self, source: str, key: str, value: object, rule: str) -> None:
        self.source, self.key, self.value, self.rule = source, key, value, rule
        shown = "(missing)" if value is MISSING else show(value)
        super().__init__(f"{source}: {key} = {shown}: {rule}")


class ScenarioError(ConfigError):
    """A bad scenario file: names the file, the key (``events[2].value``), the value and the
    rule."""


class InputError(HilError):
    """A bad input file or command-line value (a trace to identify, a fault value, key names)."""


class LinkError(HilError):
    """The rig cannot be reached, or a process on the link did not answer in time."""

    exit_code = 1


class _Missing:
    def __repr__(self) -> str:
        return "(missing)"


MISSING = _Missing()
"""The value of a key that is not there."""


class Bare(str):
    """A description shown as it is in place of a value, e.g. ``(table)``."""


def show(value: object) -> str:
    """A value as a user wrote it in TOML."""
    if isinstance(value, Bare):
        return str(value)
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)
