"""Run folders ``runs/<scenario>-<timestamp>/`` (``-sil-`` for SIL runs): what a run writes there
is listed in DESIGN §5 and written by rig.runs.pipeline in the formats of rig.records; each
folder also says what ran (:func:`describe`)."""

from __future__ import annotations

import hashlib
import platform
import shutil
import subprocess
import sys
import time
from importlib import metadata
from pathlib import Path
from typing import Any

import tomli_w

from protocol import compiled, numerics
from protocol.errors import InputError
from rig.records import jsondoc
from rig.scenario import Scenario

RUNS = Path("runs")
CHECKOUT = Path(__file__).resolve().parents[2]
LOCK_FILE = "requirements.lock"  # the exact versions and hashes make installs (Makefile)


def new_folder(scenario: str, mode: str, root: Path = RUNS, what: str = "--runs") -> Path:
    """A fresh folder: ``<scenario>-<stamp>`` for HIL, ``<scenario>-sil-<stamp>`` for SIL;
    InputError naming ``what`` (the option that chose ``root``) when it cannot be made."""
    stamp = time.strftime("%Y%m%d-%H%M%S")
    name = f"{scenario}-{stamp}" if mode == "hil" else f"{scenario}-{mode}-{stamp}"
    folder = root / name
    n = 1
    while folder.exists():
        folder = root / f"{name}-{n}"
        n += 1
    try:
        folder.mkdir(parents=True)
    except OSError as err:
        raise InputError(f"{what} {root}: cannot make a folder there ({err.strerror})") from None
    return folder


PACKAGES = ("python-can", "cantools", "eclipse-zenoh", "numpy", "scipy", "msgpack")


HIDDEN = "(hidden)"


def describe(folder: Path, cfg: dict[str, Any], scenario: Scenario) -> None:
    """Make the folder say what ran: ``config.toml`` (the effective configuration, after
    ``--set`` and the scenario's [config]), ``scenario.toml`` (the file as played) and
    ``version.json`` (flexhil's version and git commit, the command line, Python, packages, the
    lock file's hash, whether the per-tick modules ran compiled and what pinned the numerics)."""
    (folder / "config.toml").write_text(tomli_w.dumps(without_secrets(cfg)))
    if scenario.path is not None and scenario.path.is_file():
        shutil.copyfile(scenario.path, folder / "scenario.toml")
    jsondoc.write(folder / "version.json", {
        "flexhil": flexhil_version(), "git_commit": git_commit(),
        "command": [_hide_secret(arg) for arg in sys.argv],
        "scenario_file": str(scenario.path) if scenario.path else None,
        "python": platform.python_version(), "platform": platform.platform(),
        "modules": compiled.install(), "numerics": numerics.in_force(),
        "lock": lock_hash(),
        "packages": {name: _version(name) for name in PACKAGES}})


def without_secrets(cfg: dict[str, Any]) -> dict[str, Any]:
    """The configuration as written into a run folder (a CI artifact): a link password is
    replaced by HIDDEN (give the real one with --set to rerun from it)."""
    security = cfg.get("link", {}).get("security", {})
    if not security.get("password"):
        return cfg
    return {**cfg, "link": {**cfg["link"], "security": {**security, "password": HIDDEN}}}


def _hide_secret(arg: str) -> str:
    """A command-line argument as recorded: ``link.security.password=...`` hidden."""
    key, equals, _ = arg.partition("=")
    return f"{key}={HIDDEN}" if equals and key.strip() == "link.security.password" else arg


def flexhil_version() -> str:
    return _version("flexhil") or "unknown"


def lock_hash() -> str | None:
    """``sha256:<hex>`` of the checkout's lock file (what ``make`` installs), None outside a
    checkout."""
    path = CHECKOUT / LOCK_FILE
    return f"sha256:{hashlib.sha256(path.read_bytes()).hexdigest()}" if path.is_file() else None


def git_commit() -> str | None:
    """The commit of the checkout flexhil runs from, when it runs from one."""
    try:
        out = subprocess.run(["git", "-C", str(CHECKOUT), "rev-parse", "HEAD"],
                             capture_output=True, text=True, timeout=5)
    except (OSError, subprocess.TimeoutExpired):
        return None
    return out.stdout.strip() if out.returncode == 0 else None


def _version(package: str) -> str | None:
    try:
        return metadata.version(package)
    except metadata.PackageNotFoundError:
        return None
