"""Building the compiled per-tick modules (protocol.compiled) and their self-check.

A build is compiled into a temporary folder, then :func:`verify` runs the self-check case
(``python -m rig.runs.selfcheck``: a short SIL run through faults, jitter, loss and gauge noise)
once with the new build and once pure, and accepts the build only if nothing raised and every
trace column, lock and event came out bit-identical. An accepted build moves into the cache with
its toolchain line; a refused one is deleted and its reason recorded (CACHE/refused), so
the pure-Python modules run and say why.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Callable
from importlib import metadata
from pathlib import Path
from typing import TYPE_CHECKING

from protocol import compiled

if TYPE_CHECKING:
    import numpy as np

SELF_CHECK = "rig.runs.selfcheck"  # run as a module in a child process: protocol imports no rig
CHECK_TIMEOUT_S = 300.0
MYPYC_OPTIONS = {"opt_level": "3", "multi_file": True}
"""mypycify's options; part of the toolchain line, so a change rebuilds. ``multi_file`` writes a C
file per module, which the build below compiles on every core (one C file for all took gcc
~90 s alone)."""
SETUP = """\
import ast
import os
import sys
from concurrent.futures import ThreadPoolExecutor
from mypyc.build import mypycify
from setuptools import setup
from setuptools._distutils import ccompiler
out, temp, flags, options, *paths = sys.argv[1:]
extensions = mypycify(paths, target_dir=temp + "/c", **ast.literal_eval(options))
for extension in extensions:  # their lists of flags may be one list: set each flag once
    for flag in flags.split():
        if flag not in extension.extra_compile_args:
            extension.extra_compile_args.append(flag)
def compile_on_every_core(self, sources, output_dir=None, macros=None, include_dirs=None,
                          debug=0, extra_preargs=None, extra_postargs=None, depends=None):
    # CCompiler.compile, its per-file loop in threads (each runs its own compiler process)
    macros, objects, extra_postargs, pp_opts, build = self._setup_compile(
        output_dir, macros, include_dirs, sources, depends, extra_postargs)
    cc_args = self._get_cc_args(pp_opts, debug, extra_preargs)
    def one(obj):
        src, ext = build[obj]
        self._compile(obj, src, ext, cc_args, extra_postargs, pp_opts)
    with ThreadPoolExecutor(os.cpu_count() or 1) as pool:
        list(pool.map(one, objects))
    return objects
ccompiler.CCompiler.compile = compile_on_every_core
setup(name="flexhil-compiled", py_modules=[], ext_modules=extensions,
      script_args=["build_ext", "--build-lib", out, "--build-temp", temp + "/o", "-q"])
"""


class Refused(Exception):
    """The self-check refused a build; the message says why (module: error, or the first
    differing column)."""


def toolchain() -> str:
    """What made a build besides its source: mypy, setuptools, the C compiler, the flags."""
    import sysconfig

    cc = (sysconfig.get_config_var("CC") or "cc").split()[0]
    try:
        cc_version = subprocess.run([cc, "--version"], capture_output=True, text=True,
                                    timeout=30).stdout.splitlines()[0]
    except (OSError, IndexError, subprocess.TimeoutExpired):
        cc_version = cc
    versions = [f"{name} {_version(name)}" for name in ("mypy", "setuptools")]
    options = " ".join(f"{k}={v}" for k, v in MYPYC_OPTIONS.items())
    return "; ".join([*versions, cc_version, " ".join(compiled.COMPILE_FLAGS), options])


def _version(package: str) -> str:
    try:
        return metadata.version(package)
    except metadata.PackageNotFoundError:
        return "none"


def build(force: bool = False, say: Callable[[str], None] = lambda _: None
          ) -> tuple[Path, bool]:
    """Compile and check the modules into the cache unless a build of this source and toolchain
    is there (or ``force``); returns (the build's directory, whether it was built now). Raises
    Refused when the check refuses it (also, without rebuilding, when it refused the same source
    and toolchain before) and RuntimeError when compiling fails. Older builds are removed once a
    new one is accepted."""
    key, tools = compiled.source_key(), toolchain()
    target = compiled.cache_dir(key)
    marker = target / compiled.COMPLETE
    if not force and compiled.built_files(target) and marker.read_text().strip() == tools:
        return target, False
    earlier = compiled.refused_record()
    if not force and earlier.get("key") == key and earlier.get("toolchain") == tools:
        raise Refused(earlier["reason"])
    compiled.CACHE.mkdir(exist_ok=True)
    with tempfile.TemporaryDirectory(dir=compiled.CACHE, prefix=".build-") as temp:
        out = Path(temp) / "out"
        say(f"compiling {len(compiled.MODULES)} modules with mypyc (~1 min) ...")
        _compile(out, Path(temp))
        say("checking the build against the pure-Python modules ...")
        reason = verify(out)
        if reason is not None:
            (compiled.CACHE / compiled.REFUSED).write_text(json.dumps(
                {"key": key, "toolchain": tools, "reason": reason}) + "\n")
            raise Refused(reason)
        (out / compiled.COMPLETE).write_text(tools + "\n")
        for old in compiled.CACHE.iterdir():
            if old.is_dir() and not old.name.startswith("."):
                shutil.rmtree(old, ignore_errors=True)
        (compiled.CACHE / compiled.REFUSED).unlink(missing_ok=True)
        out.rename(target)
    return target, True


def _compile(out: Path, temp: Path) -> None:
    script = temp / "setup_compiled.py"
    script.write_text(SETUP)
    paths = [str(compiled.source_path(m).relative_to(compiled.ROOT)) for m in compiled.MODULES]
    done = subprocess.run([sys.executable, str(script), str(out), str(temp),
                           " ".join(compiled.COMPILE_FLAGS), repr(MYPYC_OPTIONS), *paths],
                          cwd=compiled.ROOT,
                          capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"compiling failed (exit {done.returncode}):\n"
                           f"{_tail(done.stdout + done.stderr)}")


def verify(candidate: Path) -> str | None:
    """Run the self-check case with the build in ``candidate`` and pure, side by side; None when
    both ran and agree bit for bit, else why not (one line)."""
    with tempfile.TemporaryDirectory(prefix="flexhil-check-") as temp:
        runs = {mode: _start_case(Path(temp) / f"{mode}.npz", mode, candidate)
                for mode in ("compiled", "pure")}
        failed = {mode: why for mode, (proc, out) in runs.items()
                  if (why := _finish_case(proc, out)) is not None}
        if "pure" in failed:
            return f"the self-check case fails in pure Python too: {failed['pure']}"
        if "compiled" in failed:
            return failed["compiled"]
        return compare(runs["compiled"][1], runs["pure"][1])


def _start_case(out: Path, mode: str, candidate: Path) -> tuple[subprocess.Popen, Path]:
    env = {**os.environ, compiled.PURE_ENV: "1" if mode == "pure" else "0"}
    env.pop(compiled.CANDIDATE_ENV, None)
    if mode == "compiled":
        env[compiled.CANDIDATE_ENV] = str(candidate)
    proc = subprocess.Popen([sys.executable, "-m", SELF_CHECK, str(out)], cwd=compiled.ROOT,
                            env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return proc, out


def _finish_case(proc: subprocess.Popen, out: Path) -> str | None:
    try:
        _, err = proc.communicate(timeout=CHECK_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        return f"the self-check case took over {CHECK_TIMEOUT_S:.0f} s"
    if proc.returncode != 0 or not out.is_file():
        return culprit(err) or f"the self-check case ended with exit {proc.returncode}"
    return None


_FRAME = re.compile(r'^\s*File "([^"]+)", line \d+, in ')


def culprit(traceback: str) -> str | None:
    """'<module>: <error>' of a traceback: the innermost frame in a compiled module (else the
    innermost frame) and the exception's last line."""
    lines = [line for line in traceback.strip().splitlines() if line.strip()]
    if not lines:
        return None
    sources = {compiled.source_path(m).relative_to(compiled.ROOT).as_posix(): m
               for m in compiled.MODULES}
    where = None
    for line in lines:
        match = _FRAME.match(line)
        if match:
            path = Path(match.group(1)).as_posix()
            module = next((m for rel, m in sources.items() if path.endswith(rel)), None)
            where = module or where or path
    return f"{where}: {lines[-1].strip()}" if where else lines[-1].strip()


def compare(compiled_npz: Path, pure_npz: Path) -> str | None:
    """None when both runs' columns, locks and events are bit-identical, else the first
    difference (column and tick)."""
    import numpy as np  # noqa: F811 - loaded only for a check

    with np.load(compiled_npz) as fast, np.load(pure_npz) as pure:
        if str(fast["_mode"]) != "compiled":
            return f"the build under check did not load ({fast['_mode']})"
        if set(fast.files) != set(pure.files):
            return f"trace columns differ: {sorted(set(fast.files) ^ set(pure.files))}"
        for name in sorted(pure.files):
            if name == "_mode":
                continue
            a, b = fast[name], pure[name]
            if a.shape != b.shape or a.tobytes() != b.tobytes():
                return _first_difference(name, a, b)
    return None


def _first_difference(name: str, a: np.ndarray, b: np.ndarray) -> str:
    import numpy as np  # noqa: F811

    if name == "_logs":
        return "the lock or event log differs"
    if a.shape != b.shape or a.ndim != 1:
        return f"column {name}: shape {a.shape} compiled, {b.shape} pure"
    bits_a = np.ascontiguousarray(a).view(np.uint8).reshape(len(a), -1)
    bits_b = np.ascontiguousarray(b).view(np.uint8).reshape(len(b), -1)
    tick = int(np.flatnonzero((bits_a != bits_b).any(axis=1))[0])
    return f"column {name} differs first at tick {tick} ({a[tick]!r} compiled, {b[tick]!r} pure)"


def _tail(text: str, lines: int = 30) -> str:
    return "\n".join(text.strip().splitlines()[-lines:])
