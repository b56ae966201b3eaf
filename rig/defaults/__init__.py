"""The defaults that ship with flexhil: ``hil.toml`` (every key, commented) and the bundled
``scenarios/``. ``hil`` uses ./hil.toml and ./scenarios/ of the working folder first, these
otherwise (rig.config.locate, rig.scenario.find); ``hil init`` copies them into a rig folder."""

from __future__ import annotations

from pathlib import Path

FOLDER = Path(__file__).resolve().parent
CONFIG = FOLDER / "hil.toml"
SCENARIOS = FOLDER / "scenarios"
