"""flexhil's pytest plugin: fixtures ``hil_config``, ``hil_sil``, ``hil_rig`` and the
``realtime`` marker (a test that measures real time on a shared host: rerun up to
``--hil-realtime-reruns`` times, default 2, when pytest-rerunfailures is installed).

    def test_nominal_in_sil(hil_sil):
        result = hil_sil("paper-nominal")
        assert result.passed, result.failed()

    def test_nominal_over_the_bus(hil_rig):
        result = hil_rig.run("paper-nominal")
        assert result.passed, result.failed()
"""

from __future__ import annotations

import importlib.util
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from rig.testing.setup import HilConfig, RunResult

REALTIME_RERUNS = 2


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("flexhil")
    group.addoption("--hil-folder", default=None, metavar="DIR",
                    help="rig folder of hil.toml and scenarios/ (default: the rootdir)")
    group.addoption("--hil-realtime-reruns", type=int, default=REALTIME_RERUNS, metavar="N",
                    help="reruns of a test marked realtime (default 2; 0: none)")


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers", "realtime(reason): measures real time on a shared host; rerun up to "
        "--hil-realtime-reruns times (flexhil)")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """A ``realtime`` test gets pytest-rerunfailures' ``flaky`` marker (when installed)."""
    reruns = config.getoption("--hil-realtime-reruns")
    if reruns <= 0 or importlib.util.find_spec("pytest_rerunfailures") is None:
        return
    for item in items:
        if item.get_closest_marker("realtime") and not item.get_closest_marker("flaky"):
            item.add_marker(pytest.mark.flaky(reruns=reruns, reruns_delay=2))


REPLAYED = "hil_host_stall_replay"  # the user property of a run played again (hil_rig.run)
_replays: list[str] = []


def pytest_runtest_logreport(report: pytest.TestReport) -> None:
    if report.when == "call":  # also the reports of pytest-xdist's workers
        _replays.extend(f"{report.nodeid}: {line}" for name, line in report.user_properties
                        if name == REPLAYED)


def pytest_terminal_summary(terminalreporter: Any) -> None:
    """The HIL runs played again because the host stopped the rig (HilRig.run)."""
    if _replays:
        terminalreporter.section("HIL runs played again after a host stall")
        for line in dict.fromkeys(_replays):  # a rerun's report holds the earlier lines too
            terminalreporter.line(line)


@pytest.fixture
def hil_config(request: pytest.FixtureRequest) -> HilConfig:
    """The rig folder's configuration (its hil.toml, else the bundled one) with a bus port and
    a link endpoint of this test's own."""
    folder = request.config.getoption("--hil-folder") or request.config.rootpath
    return HilConfig.for_folder(Path(folder).resolve())


@pytest.fixture
def hil_sil(hil_config: HilConfig, tmp_path: Path) -> Callable[..., RunResult]:
    """``hil_sil(scenario, *sets, compare=False)``: a ``hil sim`` of the scenario (a name from
    the rig folder's scenarios/, or a path); returns its metrics and run folder."""
    from rig.runs.pipeline import run_sil

    def run(scenario: str | Path, *sets: str, compare: bool = False) -> RunResult:
        setup = hil_config.with_sets(*sets)
        body, folder = run_sil(setup.scenario(str(scenario), sets), setup.cfg, tmp_path / "runs",
                               compare=compare)
        return RunResult(body, folder)

    return run


@pytest.fixture
def hil_rig(hil_config: HilConfig, tmp_path: Path, request: pytest.FixtureRequest
            ) -> Iterator[Any]:
    """The test's rig (rig.testing.rig.HilRig): ``start()`` gateway, emulator and controller
    and drive them (``reference``, ``fault``, ``telemetry``), or ``run(scenario)`` a whole HIL
    run; every process is stopped at teardown."""
    from rig.testing.rig import HilRig

    rig = HilRig(hil_config, tmp_path,
                 lambda line: request.node.user_properties.append((REPLAYED, line)))
    try:
        yield rig
    finally:
        rig.stop_all()
