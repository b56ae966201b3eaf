"""The inputs of ``hil run`` and ``hil sim``: the configuration and the scenario, found as DESIGN
§6 says (./hil.toml and ./scenarios/ first, then the bundled ones), and a line saying which."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from controller.under_test import load_factory
from protocol.errors import ConfigError
from rig import config, scenario


def load(args: argparse.Namespace, mode: str
         ) -> tuple[dict[str, Any], scenario.Scenario, str]:
    """The validated configuration (with ``--set``) and scenario of ``args``, the scenario with
    expectations for ``mode`` unless ``--no-expectations``, and the line that says which files
    they came from (to tell once every input has been checked)."""
    path = config.locate(args.config)
    cfg = config.load(path, args.overrides)
    scen = scenario.load(args.scenario)
    if not args.no_expectations:
        scen.require_expectations(mode)
    controller = scen.config(cfg)["controller"]
    if controller["kind"] == "python":  # one that does not import is told before any run
        load_factory(controller["factory"])
    if controller["kind"] == "external" and mode == "sil":
        raise ConfigError("hil.toml", "controller.kind", "external",
                          "an external controller needs the bus: use hil run (hil sim runs "
                          "builtin or python controllers)")
    return cfg, scen, f"config {config.origin(path)}; scenario {config.origin(scen.path)}"


def tell(line: str) -> None:
    """A line about the run on stderr (stdout may be the --json summary)."""
    print(line, file=sys.stderr, flush=True)
