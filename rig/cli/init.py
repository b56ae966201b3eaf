"""``hil init DIR``: a rig folder of the user's own (DESIGN §6): ``hil.toml`` (every key,
commented), ``scenarios/`` (the bundled ones, to edit), ``tests/test_scenarios.py`` (an example
on the pytest plugin), ``pytest.ini`` and a short README. ``hil`` and ``pytest`` work there at
once."""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path
from typing import Any

from protocol.errors import InputError
from rig import defaults

TEMPLATES = Path(__file__).resolve().parents[1] / "init"


def register(subparsers: Any, common: argparse.ArgumentParser) -> None:
    p = subparsers.add_parser("init", help="write a rig folder: hil.toml, scenarios/, tests/")
    p.add_argument("folder", metavar="DIR", help="the folder to write (new, or empty)")
    p.add_argument("--force", action="store_true",
                   help="write into a folder that has files (overwriting the ones of a rig folder)")
    p.set_defaults(func=run)


def files() -> dict[str, Path]:
    """Each file of a rig folder (relative path) and where it comes from."""
    out = {"hil.toml": defaults.CONFIG, "README.md": TEMPLATES / "README.md",
           "pytest.ini": TEMPLATES / "pytest.ini",
           "tests/test_scenarios.py": TEMPLATES / "test_scenarios.py"}
    for path in sorted(defaults.SCENARIOS.glob("*.toml")):
        out[f"scenarios/{path.name}"] = path
    return out


def run(args: argparse.Namespace) -> int:
    folder = Path(args.folder)
    if folder.exists() and not folder.is_dir():
        raise InputError(f"hil init {folder}: is a file, not a folder")
    if folder.is_dir() and any(folder.iterdir()) and not args.force:
        raise InputError(f"hil init {folder}: the folder has files already; choose a new one "
                         "or give --force")
    written = files()
    try:
        for name, source in written.items():
            target = folder / name
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(source, target)
    except OSError as err:
        raise InputError(f"hil init {folder}: cannot write {err.filename}: "
                         f"{err.strerror}") from None
    scenarios = sum(name.startswith("scenarios/") for name in written)
    print(f"rig folder {folder}: hil.toml, scenarios/ ({scenarios} scenarios), "
          f"tests/test_scenarios.py, pytest.ini, README.md\n"
          f"next: cd {folder} && hil sim paper-nominal && pytest")
    return 0
