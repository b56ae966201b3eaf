"""Compiled twins of the per-tick modules: the same Python source, compiled ahead with mypyc into
a cache keyed by that source, and imported in its place while the key matches and the build
passed its self-check.

Why: a SIL tick is ~50 small calls of plant, link and controller code; compiled, a sweep cell runs
about twice as fast, with the same IEEE arithmetic in the same order (``-ffp-contract=off``: no
fused multiply-adds), so results are bit-identical to the pure-Python run.

Why a self-check: mypyc trusts the types mypy infers, and a newer mypy (or numpy's stubs) can
infer a narrower one than the code meets at run time (a float where an array flows). So a build is
used only after it reproduced the pure-Python modules bit for bit on a short SIL case
(protocol.compiled_build.verify); a refused build is kept out, and the reason is recorded.

* ``python -m protocol.compiled`` builds and checks the cache (``make setup`` does; a no-op while
  it matches the source and the toolchain); it needs mypy (the ``compile`` extra) and a C
  compiler.
* :func:`install` (run by the ``controller``, ``emulator`` and ``rig`` packages before any of
  their modules) puts the cache's modules first on the import path, all or none: an edited source
  or another numpy changes the key, and the pure-Python modules run until the cache is rebuilt.
* ``FLEXHIL_PURE_PYTHON=1`` in the environment keeps the pure-Python modules (profiling,
  debugging).
"""

from __future__ import annotations

import argparse
import hashlib
import importlib.abc
import importlib.machinery
import importlib.util
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from types import ModuleType

ROOT = Path(__file__).resolve().parents[1]  # the directory that holds the packages
CACHE_ENV = "FLEXHIL_COMPILED_CACHE"  # another cache folder (make canary: a throwaway one)
CACHE = Path(os.environ.get(CACHE_ENV) or ROOT / ".compiled")
PURE_ENV = "FLEXHIL_PURE_PYTHON"
CANDIDATE_ENV = "FLEXHIL_COMPILED_CANDIDATE"  # a build under self-check: load it, unchecked
MODULES = (  # the per-tick code of SIL, the emulator and the controller
    "emulator.plant", "emulator.drive", "emulator.sensors",
    "rig.link.delayline", "rig.link.simlink", "rig.runs.sil",
    "controller.core", "controller.smith", "controller.bumpless", "controller.fractional",
    "controller.reference", "controller.filter_f", "controller.model", "controller.commander",
    "controller.sentinel", "controller.estimator_frequency", "controller.estimator_delay.exact",
    "controller.estimator_delay.fit", "controller.estimator_delay.pade",
    *(f"controller.supervisor.{name}" for name in (
        "supervisor", "tau", "omega", "rest", "modes", "error_detector", "monitor", "readings",
        "settings", "history", "retune")),
)
EXTENSION = importlib.machinery.EXTENSION_SUFFIXES[0]
COMPLETE = "complete"  # a build's marker: its toolchain line, written once it passed the check
REFUSED = "refused"  # CACHE/refused: JSON of the last build the check refused
COMPILE_FLAGS = ("-ffp-contract=off",)  # added to mypyc's flags; part of the key


def source_path(module: str) -> Path:
    """The source file of ``module`` (a module, not a package)."""
    return ROOT.joinpath(*module.split(".")).with_suffix(".py")


def _version_stamp(package: str, file: str) -> bytes:
    """A package's version file, read from disk without importing the package: numpy's stubs
    shape the types mypyc assumes, and mypy is the compiler."""
    spec = importlib.util.find_spec(package)
    if spec is None or not spec.submodule_search_locations:
        return f"no {package}".encode()
    version = Path(next(iter(spec.submodule_search_locations))) / file
    return version.read_bytes() if version.is_file() else package.encode()


def source_key() -> str:
    """Hash of the interpreter's ABI, the compile flags, numpy's and mypy's versions and every
    compiled module's name and source."""
    digest = hashlib.sha256(f"{sys.implementation.cache_tag}{EXTENSION}".encode())
    digest.update(" ".join(COMPILE_FLAGS).encode() + b"\0")
    for package, file in (("numpy", "version.py"), ("mypy", "version.py")):
        digest.update(_version_stamp(package, file) + b"\0")
    for module in MODULES:
        digest.update(module.encode() + b"\0" + source_path(module).read_bytes() + b"\0")
    return digest.hexdigest()[:16]


def cache_dir(key: str | None = None) -> Path:
    """Where the build of ``key`` (default: of the present source) is kept."""
    return CACHE / (key or source_key())


class _CompiledFinder(importlib.abc.MetaPathFinder):
    """Finds the cache's extension modules (the compiled modules and their shared library)."""

    def __init__(self, files: dict[str, Path]) -> None:
        self.files = files

    def find_spec(self, fullname: str, path: Sequence[str] | None = None,
                  target: ModuleType | None = None) -> importlib.machinery.ModuleSpec | None:
        location = self.files.get(fullname)
        if location is None:
            return None
        return importlib.util.spec_from_file_location(fullname, location)


_state: dict[str, str] = {}


def install() -> str:
    """Import the compiled modules from the cache if a checked build matches the source; returns
    the mode in force: "compiled", "pure" (no matching build), "pure (compiled modules refused:
    <why>)" or "pure (FLEXHIL_PURE_PYTHON)". Idempotent: the first call decides for the
    process."""
    if "mode" in _state:
        return _state["mode"]
    mode = "pure"
    candidate = os.environ.get(CANDIDATE_ENV, "")
    if os.environ.get(PURE_ENV, "") not in ("", "0"):
        mode = f"pure ({PURE_ENV})"
    else:
        key = None if candidate else source_key()
        files = (built_files(Path(candidate), checked=False) if candidate
                 else built_files(cache_dir(key)) if CACHE.is_dir() else {})
        if files and not any(name in sys.modules for name in MODULES):
            sys.meta_path.insert(0, _CompiledFinder(files))
            mode = "compiled"
        elif key and not files and (why := refusal(key)):
            mode = f"pure (compiled modules refused: {why})"
    _state["mode"] = mode
    return mode


def refusal(key: str | None = None) -> str | None:
    """Why the self-check refused the build of ``key`` (default: the present source), if it
    did."""
    record = refused_record()
    if not record:
        return None
    return record["reason"] if record.get("key") == (key or source_key()) else None


def refused_record() -> dict[str, str]:
    """CACHE/refused: the key, toolchain and reason of the last build the check refused."""
    path = CACHE / REFUSED
    if not path.is_file():
        return {}
    import json

    try:
        record = json.loads(path.read_text())
    except ValueError:
        return {}
    return record if isinstance(record, dict) else {}


def built_files(directory: Path, checked: bool = True) -> dict[str, Path]:
    """{module name: extension file} of a complete build in ``directory`` ({} if none); a
    ``checked`` one must have passed the self-check (its COMPLETE marker)."""
    if checked and not (directory / COMPLETE).is_file():
        return {}
    files = {}
    for path in directory.rglob(f"*{EXTENSION}"):
        parts = path.relative_to(directory).with_name(path.name[: -len(EXTENSION)]).parts
        files[".".join(parts)] = path
    return files if all(name in files for name in MODULES) else {}


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m protocol.compiled [--force] [--check]``: exit 0 when a checked build is in
    force, 1 when it could not be made or was refused (the pure-Python modules run), 2 without
    mypy."""
    parser = argparse.ArgumentParser(prog="python -m protocol.compiled", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--force", action="store_true", help="rebuild even if up to date")
    parser.add_argument("--check", action="store_true",
                        help="only say whether the build matches the source (exit 1 if not)")
    args = parser.parse_args(argv)
    if args.check:
        key = source_key()
        ok = bool(built_files(cache_dir(key)))
        why = refusal(key)
        state = "up to date" if ok else f"refused: {why}" if why else "missing or stale"
        print(f"compiled modules: {state} ({cache_dir(key)})")
        return 0 if ok else 1
    try:
        import mypyc  # noqa: F401
    except ImportError:
        print("compiling needs mypy: pip install 'flexhil[compile]' (the pure-Python modules "
              "run meanwhile)", file=sys.stderr)
        return 2
    from protocol import compiled_build

    start = time.monotonic()
    try:
        target, built = compiled_build.build(args.force, say=print)
    except compiled_build.Refused as refused:
        print(f"compiled modules refused: {refused}; running pure Python", file=sys.stderr)
        return 1
    except RuntimeError as error:
        print(f"error: {error}\n(the pure-Python modules run meanwhile)", file=sys.stderr)
        return 1
    took = f" and checked in {time.monotonic() - start:.0f} s" if built else ": up to date"
    print(f"compiled modules{took}: {target}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
