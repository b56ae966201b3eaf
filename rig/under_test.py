"""The controller under test of a configuration (``controller.kind``, DESIGN §6): flexhil's
ControllerCore (``builtin``) or a user's object loaded from ``controller.factory`` and adapted
by controller.under_test.PythonCore (``python``); an ``external`` one is not flexhil's to run.
Loading imports the user's module, with the working folder (a rig folder) first on the path.
"""

from __future__ import annotations

import importlib
import sys
from pathlib import Path
from typing import Any

from protocol.errors import ConfigError


def load_factory(spec: str, search: Path | None = None) -> Any:
    """The callable named by ``package.module:callable``, imported with ``search`` (default the
    working folder) first on the module path; ConfigError naming ``controller.factory``."""
    module_name, _, attr = spec.strip().partition(":")
    folder = str((search or Path.cwd()).resolve())
    if folder not in sys.path:
        sys.path.insert(0, folder)
    try:
        target: Any = importlib.import_module(module_name)
        for name in attr.split("."):
            target = getattr(target, name)
    except Exception as err:  # noqa: BLE001 - the user's module: any error at import, told
        raise ConfigError("hil.toml", "controller.factory", spec,
                          f"cannot be loaded ({type(err).__name__}: {err})") from None
    if not callable(target):
        raise ConfigError("hil.toml", "controller.factory", spec, "is not callable")
    return target


def build_core(cfg: dict[str, Any], ts_s: float | None = None,
               inline_fit: bool = True) -> Any:
    """The controller under test of a validated configuration (not for ``external``: that one
    is not flexhil's to run)."""
    from controller.core import ControllerCore  # the controller's numerics: only when built
    from controller.under_test import PythonCore

    kind = cfg["controller"]["kind"]
    if kind == "builtin":
        return ControllerCore.from_config(cfg, ts_s, inline_fit)
    if kind == "python":
        spec = cfg["controller"]["factory"]
        factory = load_factory(spec)
        try:
            return PythonCore(factory(cfg))
        except Exception as err:  # noqa: BLE001 - the user's code: tell what it raised
            raise ConfigError("hil.toml", "controller.factory", spec,
                              f"failed to build the controller ({type(err).__name__}: {err})"
                              ) from None
    raise ConfigError("hil.toml", "controller.kind", kind,
                      "an external controller runs on its own: use hil run (it waits for it)")
