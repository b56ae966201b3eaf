"""The inputs of ``hil run`` and ``hil sim``: the configuration and the scenario, found as DESIGN
§6 says (./hil.toml and ./scenarios/ first, then the bundled ones), and a line saying which."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from protocol.errors import ConfigError
from rig import config, scenario
from rig.under_test import load_factory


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
    scen = scen.with_sets(args.overrides)
    check_controller(scen, scen.config(cfg)["controller"], mode)
    return cfg, scen, f"config {config.origin(path)}; scenario {config.origin(scen.path)}"


def check_controller(scen: scenario.Scenario, controller: dict[str, Any], mode: str) -> None:
    """The controller under test can run this scenario in this mode (told before any run)."""
    kind = controller["kind"]
    if kind == "python":
        load_factory(controller["factory"])
    if kind == "external" and mode == "sil":
        raise ConfigError("hil.toml", "controller.kind", kind,
                          "an external controller needs the bus: use hil run (hil sim runs "
                          "builtin or python controllers)")
    if kind == "external" and any(e.kind == "controller_restart" for e in scen.events):
        raise ConfigError("hil.toml", "controller.kind", kind,
                          f"scenario {scen.name} restarts the controller (controller_restart), "
                          "which hil run can do only to a controller it starts")


def tell(line: str) -> None:
    """A line about the run on stderr (stdout may be the --json summary)."""
    print(line, file=sys.stderr, flush=True)
