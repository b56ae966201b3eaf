"""The compiled per-tick modules (protocol.compiled): present where they can be built, loaded
only while they match the source, and bit-identical to the pure-Python modules in SIL."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from protocol import compiled

CAN_BUILD = importlib.util.find_spec("mypyc") is not None
RUN = """\
import sys
import numpy as np
from protocol import compiled
from rig import config, scenario
from rig.runs.sil import simulate
scen = scenario.load(sys.argv[1])
cfg = scen.config(config.load())
for item in sys.argv[3:]:
    config.apply_override(cfg, item)
result = simulate(cfg, scen)
np.savez(sys.argv[2], mode=compiled.install(), **result.trace)
"""


def _run(tmp_path: Path, mode: str, scenario: str, *overrides: str) -> dict[str, np.ndarray]:
    out = tmp_path / f"{scenario}-{mode}.npz"
    env = {**os.environ, compiled.PURE_ENV: "1" if mode == "pure" else "0"}
    subprocess.run([sys.executable, "-c", RUN, scenario, str(out), *overrides], env=env,
                   check=True, cwd=tmp_path, timeout=240)
    with np.load(out) as data:
        return dict(data)


@pytest.mark.skipif(not CAN_BUILD, reason="mypy (the compile extra) is not installed")
def test_the_build_matches_the_source() -> None:
    """Where mypyc is installed (``make`` installs it and builds), the build is current: a
    missing or stale one means every run took the pure-Python modules."""
    assert compiled._built_files(compiled.cache_dir()), (
        f"no compiled build matches the source in {compiled.CACHE}: python -m protocol.compiled")


@pytest.mark.slow
@pytest.mark.skipif(not compiled._built_files(compiled.cache_dir()),
                    reason="no compiled build matches the source (python -m protocol.compiled)")
@pytest.mark.parametrize(("scenario", "overrides"), [
    ("delay-jump", ()),
    ("paper-nominal", ("link.jitter_s=0.005", "link.loss=0.02", "gauge.noise_std_nm=0.015")),
])
def test_compiled_and_pure_runs_are_bit_identical(tmp_path: Path, scenario: str,
                                                  overrides: tuple[str, ...]) -> None:
    fast = _run(tmp_path, "compiled", scenario, *overrides)
    pure = _run(tmp_path, "pure", scenario, *overrides)
    assert str(fast.pop("mode")) == "compiled"
    assert str(pure.pop("mode")).startswith("pure")
    assert fast.keys() == pure.keys()
    for name, column in pure.items():
        np.testing.assert_array_equal(fast[name], column, err_msg=name)
    assert np.nanmax(np.abs(pure["theta_t_rad"])) > 0.1, "the arm moved"


def test_a_changed_source_changes_the_key(tmp_path: Path, monkeypatch: pytest.MonkeyPatch
                                          ) -> None:
    """The key covers every compiled module's source: one edited byte and the build is stale."""
    for module in compiled.MODULES:
        target = tmp_path / compiled.source_path(module).relative_to(compiled.ROOT)
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(compiled.source_path(module).read_bytes())
    monkeypatch.setattr(compiled, "ROOT", tmp_path)
    before = compiled.source_key()
    edited = compiled.source_path(compiled.MODULES[-1])
    edited.write_bytes(edited.read_bytes() + b"\n")
    assert compiled.source_key() != before


def test_an_incomplete_build_is_not_loaded(tmp_path: Path) -> None:
    """Only a directory marked complete and holding every module counts as a build."""
    for module in compiled.MODULES:
        path = tmp_path.joinpath(*module.split(".")).with_name(
            module.rsplit(".", 1)[-1] + compiled.EXTENSION)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(b"")
    assert compiled._built_files(tmp_path) == {}, "not marked complete"
    (tmp_path / "complete").write_text("key\n")
    assert set(compiled._built_files(tmp_path)) == set(compiled.MODULES)
    path.unlink()
    assert compiled._built_files(tmp_path) == {}, "a module missing"


def test_the_environment_keeps_the_pure_modules() -> None:
    code = "import rig.runs.sil as s, protocol.compiled as c; print(c.install(), '|', s.__file__)"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env={**os.environ, compiled.PURE_ENV: "1"}, check=True)
    mode, where = (part.strip() for part in done.stdout.split("|"))
    assert mode.startswith("pure") and where.endswith("sil.py"), done.stdout
