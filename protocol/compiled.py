"""Compiled twins of the per-tick modules: the same Python source, compiled ahead with mypyc into
a cache keyed by that source, and imported in its place while the key matches.

Why: a SIL tick is ~50 small calls of plant, link and controller code; compiled, a sweep cell runs
about twice as fast, with the same IEEE arithmetic in the same order (``-ffp-contract=off``: no
fused multiply-adds), so results are bit-identical to the pure-Python run.

* ``python -m protocol.compiled`` builds the cache (``make setup`` does; a no-op while it matches
  the source); it needs mypy (the ``compile`` extra) and a C compiler.
* :func:`install` (run by the ``controller``, ``emulator`` and ``rig`` packages before any of
  their modules) puts the cache's modules first on the import path, all or none: an edited source
  changes the key, and the pure-Python modules run until the cache is rebuilt.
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
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from types import ModuleType

ROOT = Path(__file__).resolve().parents[1]  # the directory that holds the packages
CACHE = ROOT / ".compiled"
PURE_ENV = "FLEXHIL_PURE_PYTHON"
MODULES = (  # the per-tick code of SIL, the emulator and the controller
    "emulator.plant", "emulator.drive", "emulator.sensors",
    "rig.link.delayline", "rig.link.simlink", "rig.runs.sil",
    "controller.core", "controller.smith", "controller.bumpless", "controller.fractional",
    "controller.reference", "controller.filter_f", "controller.model", "controller.commander",
    "controller.sentinel", "controller.estimator_frequency", "controller.estimator_delay.exact",
    "controller.estimator_delay.fit", "controller.estimator_delay.pade",
    *(f"controller.supervisor.{name}" for name in (
        "supervisor", "tau", "omega", "rest", "modes", "error_detector", "readings", "settings",
        "history", "retune")),
)
EXTENSION = importlib.machinery.EXTENSION_SUFFIXES[0]


def source_path(module: str) -> Path:
    """The source file of ``module`` (a module, not a package)."""
    return ROOT.joinpath(*module.split(".")).with_suffix(".py")


def source_key() -> str:
    """Hash of the interpreter's ABI and every compiled module's name and source."""
    digest = hashlib.sha256(f"{sys.implementation.cache_tag}{EXTENSION}".encode())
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
    """Import the compiled modules from the cache if it matches the source; returns the mode in
    force: "compiled", "pure" (no matching build) or "pure (FLEXHIL_PURE_PYTHON)". Idempotent:
    the first call decides for the process."""
    if "mode" in _state:
        return _state["mode"]
    mode = "pure"
    if os.environ.get(PURE_ENV, "") not in ("", "0"):
        mode = f"pure ({PURE_ENV})"
    else:
        files = _built_files(cache_dir()) if CACHE.is_dir() else {}
        if files and not any(name in sys.modules for name in MODULES):
            sys.meta_path.insert(0, _CompiledFinder(files))
            mode = "compiled"
    _state["mode"] = mode
    return mode


def _built_files(directory: Path) -> dict[str, Path]:
    """{module name: extension file} of a complete build in ``directory`` ({} if none)."""
    if not (directory / "complete").is_file():
        return {}
    files = {}
    for path in directory.rglob(f"*{EXTENSION}"):
        parts = path.relative_to(directory).with_name(path.name[: -len(EXTENSION)]).parts
        files[".".join(parts)] = path
    return files if all(name in files for name in MODULES) else {}


SETUP = """\
import sys
from mypyc.build import mypycify
from setuptools import setup
out, temp, *paths = sys.argv[1:]
extensions = mypycify(paths, opt_level="3", target_dir=temp + "/c")
for extension in extensions:  # their lists of flags may be one list: set it once
    if "-ffp-contract=off" not in extension.extra_compile_args:
        extension.extra_compile_args.append("-ffp-contract=off")
setup(name="flexhil-compiled", py_modules=[], ext_modules=extensions,
      script_args=["build_ext", "--build-lib", out, "--build-temp", temp + "/o", "-q"])
"""


def build(force: bool = False) -> tuple[Path, bool]:
    """Compile the modules into the cache unless it matches the source already (or ``force``);
    returns (the build's directory, whether it was built now). Older builds are removed."""
    key = source_key()
    target = cache_dir(key)
    if _built_files(target) and not force:
        return target, False
    CACHE.mkdir(exist_ok=True)
    with tempfile.TemporaryDirectory(dir=CACHE, prefix=".build-") as temp:
        out = Path(temp) / "out"
        script = Path(temp) / "setup_compiled.py"
        script.write_text(SETUP)
        paths = [str(source_path(m).relative_to(ROOT)) for m in MODULES]
        done = subprocess.run([sys.executable, str(script), str(out), temp, *paths], cwd=ROOT,
                              capture_output=True, text=True)
        if done.returncode != 0:
            raise RuntimeError(f"compiling failed (exit {done.returncode}):\n"
                               f"{_tail(done.stdout + done.stderr)}")
        (out / "complete").write_text(key + "\n")
        for old in CACHE.iterdir():
            if old.is_dir() and not old.name.startswith("."):
                shutil.rmtree(old, ignore_errors=True)
        out.rename(target)
    return target, True


def _tail(text: str, lines: int = 30) -> str:
    return "\n".join(text.strip().splitlines()[-lines:])


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m protocol.compiled [--force] [--check]``."""
    parser = argparse.ArgumentParser(prog="python -m protocol.compiled", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--force", action="store_true", help="rebuild even if up to date")
    parser.add_argument("--check", action="store_true",
                        help="only say whether the build matches the source (exit 1 if not)")
    args = parser.parse_args(argv)
    if args.check:
        ok = bool(_built_files(cache_dir()))
        print(f"compiled modules: {'up to date' if ok else 'missing or stale'} ({cache_dir()})")
        return 0 if ok else 1
    try:
        import mypyc  # noqa: F401
    except ImportError:
        print("compiling needs mypy: pip install 'flexhil[compile]' (the pure-Python modules "
              "run meanwhile)", file=sys.stderr)
        return 2
    start = time.monotonic()
    if not _built_files(cache_dir()) or args.force:
        print(f"compiling {len(MODULES)} modules with mypyc (~1 min) ...", flush=True)
    try:
        target, built = build(args.force)
    except RuntimeError as error:
        print(f"error: {error}\n(the pure-Python modules run meanwhile)", file=sys.stderr)
        return 1
    took = f" in {time.monotonic() - start:.0f} s" if built else ": already up to date"
    print(f"compiled modules{took}: {target}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
