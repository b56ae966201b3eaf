"""The compiled per-tick modules (protocol.compiled): present where they can be built, loaded
only while they match the source, and bit-identical to the pure-Python modules in SIL."""

from __future__ import annotations

import importlib.util
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from protocol import compiled, compiled_build
from tests.conftest import first_moves

CAN_BUILD = importlib.util.find_spec("mypyc") is not None
RUN = """\
import sys
import numpy as np
from protocol import compiled, compiled_build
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
    assert compiled.built_files(compiled.cache_dir()), (
        f"no compiled build matches the source in {compiled.CACHE}: python -m protocol.compiled")


@pytest.mark.slow
@pytest.mark.skipif(not compiled.built_files(compiled.cache_dir()),
                    reason="no compiled build matches the source (python -m protocol.compiled)")
@pytest.mark.parametrize(("scenario", "moves", "overrides"), [
    ("delay-jump", None, ()),
    # its noise makes the supervisor refit often (~0.45 s of fits per simulated second)
    ("paper-nominal", 2, ("link.jitter_s=0.005", "link.loss=0.02", "gauge.noise_std_nm=0.015")),
])
def test_compiled_and_pure_runs_are_bit_identical(tmp_path: Path, scenario: str,
                                                  moves: int | None,
                                                  overrides: tuple[str, ...]) -> None:
    """Every trace column, bit for bit: a whole scenario, and the identifying and a tuned move
    of another on a jittery lossy link with 15x the gauge noise."""
    if moves is not None:
        scenario = str(first_moves(scenario, moves, tmp_path))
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
    assert compiled.built_files(tmp_path) == {}, "not marked complete"
    (tmp_path / "complete").write_text("key\n")
    assert set(compiled.built_files(tmp_path)) == set(compiled.MODULES)
    path.unlink()
    assert compiled.built_files(tmp_path) == {}, "a module missing"


def test_the_environment_keeps_the_pure_modules() -> None:
    code = "import rig.runs.sil as s, protocol.compiled as c; print(c.install(), '|', s.__file__)"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env={**os.environ, compiled.PURE_ENV: "1"}, check=True)
    mode, where = (part.strip() for part in done.stdout.split("|"))
    assert mode.startswith("pure") and where.endswith("sil.py"), done.stdout


def _checked_build() -> Path | None:
    target = compiled.cache_dir()
    return target if compiled.built_files(target) else None


@pytest.mark.slow
@pytest.mark.skipif(_checked_build() is None,
                    reason="no compiled build matches the source (python -m protocol.compiled)")
def test_a_wrong_module_is_refused_and_the_pure_modules_say_why(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
        ) -> None:
    """A build whose emulator.plant is another module's code: the self-check refuses it, the
    cache keeps no build, the reason is recorded and install() runs pure and says why."""
    good = _checked_build()
    assert good is not None

    def wrong_build(out: Path, temp: Path) -> None:
        shutil.copytree(good, out)
        (out / compiled.COMPLETE).unlink()
        plant = out / "emulator" / f"plant{compiled.EXTENSION}"
        shutil.copyfile(out / "emulator" / f"drive{compiled.EXTENSION}", plant)

    monkeypatch.setattr(compiled, "CACHE", tmp_path / "cache")
    monkeypatch.setattr(compiled_build, "_compile", wrong_build)
    assert compiled.main([]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("compiled modules refused: "), err
    assert err[0].endswith("; running pure Python") and "plant" in err[0], err
    assert not compiled.built_files(compiled.cache_dir()), "nothing accepted into the cache"
    why = compiled.refusal()
    assert why is not None and why in err[0]
    monkeypatch.setattr(compiled, "_state", {})
    assert compiled.install() == f"pure (compiled modules refused: {why})"
    assert compiled.main(["--check"]) == 1, "the refused build is not in force"


def test_the_check_names_the_first_differing_column_and_tick(tmp_path: Path) -> None:
    """One flipped bit in one column of the compiled run is found, by column and tick."""
    column = np.linspace(0.0, 1.0, 50)
    np.savez(tmp_path / "pure.npz", _mode=np.array("pure"), _logs=np.array("{}"),
             theta_m_rad=column, r_rad=column)
    flipped = column.copy()
    flipped.view(np.uint64)[17] ^= 1
    np.savez(tmp_path / "fast.npz", _mode=np.array("compiled"), _logs=np.array("{}"),
             theta_m_rad=column, r_rad=flipped)
    why = compiled_build.compare(tmp_path / "fast.npz", tmp_path / "pure.npz")
    assert why is not None and why.startswith("column r_rad differs first at tick 17"), why
    np.savez(tmp_path / "same.npz", _mode=np.array("compiled"), _logs=np.array("{}"),
             theta_m_rad=column, r_rad=column)
    assert compiled_build.compare(tmp_path / "same.npz", tmp_path / "pure.npz") is None


def test_the_key_covers_the_compiler(monkeypatch: pytest.MonkeyPatch) -> None:
    """Another mypy is another build: its version file is part of the key."""
    before = compiled.source_key()
    real = compiled._version_stamp
    monkeypatch.setattr(compiled, "_version_stamp", lambda package, file: (
        b"__version__ = '0.0'" if package == "mypy" else real(package, file)))
    assert compiled.source_key() != before
