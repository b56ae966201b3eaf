"""The user documentation generated from the code (rig.docs) is up to date, names every registry
entry, and what it shows works: the worked scenario loads, the documented ranges and defaults are
the validator's, the E2E code is profile 1 as protocol.e2e computes it, the metrics' "computed in"
is what a SIL run computes, and the example external controller drives the emulated drive."""

from __future__ import annotations

import math
import re
import shutil
import sys
import threading

import pytest
from hypothesis import given
from hypothesis import strategies as st

from emulator.drive import ENABLED, NO_FAULT
from emulator.node import EmulatorNode
from protocol import e2e
from protocol.bus import open_bus
from protocol.errors import ScenarioError
from protocol.faults import EVENTS
from protocol.frames import DBC_PATH, database
from rig import config, docs, scenario
from rig.docs import contract, scenarios
from rig.runs.evaluate import evaluate_sil
from rig.runs.sil import simulate
from tests.conftest import realtime

SCENARIOS, CONTRACT = docs.DOCS / "scenarios.md", docs.DOCS / "controller-under-test.md"
RUN_GENERATOR = "docs/ is out of date: run `python -m rig.docs` and commit the result"


def test_the_documents_are_what_the_generator_writes_now():
    assert docs.stale() == [], RUN_GENERATOR


def test_every_table_key_event_kind_and_metric_is_in_scenarios_md():
    text = SCENARIOS.read_text()
    names = [*scenario.METRICS, *EVENTS, *config.RULES]
    names += [f"[[{t}]]" if t in scenario.ARRAYS else f"[{t}]" for t in scenario.TABLES]
    missing = [name for name in names if f"`{name}`" not in text]
    for table, keys in scenario.TABLES.items():
        section = text.split(f"### `{'[[' if table in scenario.ARRAYS else '['}{table}")[1]
        section = section.split("\n### ")[0].split("\n## ")[0]
        missing += [f"{table}.{key}" for key in keys or () if f"| `{key}` |" not in section]
    assert missing == [], f"not in docs/scenarios.md: {missing}; {RUN_GENERATOR}"


def test_every_frame_and_signal_of_the_dbc_is_in_the_contract():
    text = CONTRACT.read_text()
    missing = [m.name for m in database().messages if f"`{m.name}` (0x{m.frame_id:03X}" not in text]
    missing += [f"{m.name}.{s.name}" for m in database().messages for s in m.signals
                if f"| `{s.name}` |" not in text.split(f"#### `{m.name}`")[1].split("####")[0]]
    assert missing == [], f"not in docs/controller-under-test.md: {missing}; {RUN_GENERATOR}"


def test_a_generated_block_the_file_lacks_or_does_not_know_is_an_error():
    blocks = {"a": "one", "b": "two"}
    text = "x\n<!-- BEGIN GENERATED a -->\nold\n<!-- END GENERATED a -->\ny\n"
    with pytest.raises(ValueError, match=r"unknown \[\], missing \['b'\]"):
        docs.fill(text, blocks, "t.md")
    assert docs.fill(text, {"a": "new"}, "t.md") == (
        "x\n<!-- BEGIN GENERATED a -->\nnew\n<!-- END GENERATED a -->\ny\n")


def test_check_exits_1_on_a_stale_copy_and_0_on_a_fresh_one(tmp_path, capsys):
    for path in (SCENARIOS, CONTRACT):
        shutil.copy(path, tmp_path / path.name)
    assert docs.main(["--check", "--docs", str(tmp_path)]) == 0
    (tmp_path / SCENARIOS.name).write_text("old\n")
    assert docs.main(["--check", "--docs", str(tmp_path)]) == 1
    assert "out of date" in capsys.readouterr().err
    assert docs.main(["--docs", str(tmp_path)]) == 0 and docs.stale(tmp_path) == []


def test_the_worked_example_is_a_valid_scenario_for_both_modes(tmp_path):
    path = tmp_path / "example.toml"
    path.write_text(scenarios.EXAMPLE)
    example = scenario.load(str(path))
    for mode in ("sil", "hil"):
        example.require_expectations(mode)
    assert example.moves[0].duration_s == 0.4 and example.moves[0].shape == "quintic"
    assert [e.kind for e in example.events] == ["payload"]
    assert f"```toml\n{scenarios.EXAMPLE}```" in SCENARIOS.read_text()


HEAD = '[scenario]\nname = "t"\nduration_s = {duration}\n'
ROWS = {"moves": '[[moves]]\nat_s = 1.0\nto_rad = 0.5\n',
        "events": '[[events]]\nat_s = 1.0\nkind = "payload"\nvalue = 0.1\n'}
NUMBERS = [(name, key) for name, key in scenario.KEYS.items()
           if key.type == "number" and (key.lo is not None or key.hi is not None)]


def _scenario(tmp_path, spec: str, value: float) -> scenario.Scenario:
    table, _, name = spec.partition(".")
    duration = value if spec == "scenario.duration_s" else 5.0
    text = HEAD.format(duration=duration)
    if table in ROWS:
        text += re.sub(rf"^{name} = .*$", f"{name} = {value!r}", ROWS[table], flags=re.M)
        if f"{name} =" not in ROWS[table]:
            text += f"{name} = {value!r}\n"
    path = tmp_path / "t.toml"
    path.write_text(text)
    return scenario.load(str(path))


@pytest.mark.parametrize("spec, key", NUMBERS, ids=[name for name, _ in NUMBERS])
def test_the_documented_range_of_a_key_is_the_one_enforced(tmp_path, spec, key):
    hi = 5.0 if key.hi == scenario.DURATION else key.hi
    for edge, outside in ((key.lo, -1), (hi, 1)):
        if edge is None:
            continue
        _scenario(tmp_path, spec, edge)  # the edge itself is allowed
        beyond = edge + outside * max(1e-6, abs(edge) * 1e-6)
        with pytest.raises(ScenarioError, match=re.escape(spec.partition(".")[2])):
            _scenario(tmp_path, spec, beyond)


def test_the_documented_defaults_are_the_ones_applied(tmp_path):
    path = tmp_path / "t.toml"
    path.write_text(HEAD.format(duration=5.0) + ROWS["moves"]
                    + '[[expect]]\nmetric = "sim.realtime_factor"\nop = ">"\nbound = 0\n')
    loaded = scenario.load(str(path))
    keys = scenario.KEYS
    assert loaded.name == "t" and loaded.description == keys["scenario.description"].default
    assert loaded.moves[0].duration_s == keys["moves.duration_s"].default
    assert loaded.moves[0].shape == keys["moves.shape"].default
    assert loaded.expectations[0].mode == keys["expect.mode"].default


namespace: dict = {}
exec(contract.E2E_CODE, namespace)  # the document's code, as a user would paste it
FRAME_IDS = [m.frame_id for m in database().messages]


@given(frame_id=st.sampled_from(FRAME_IDS), payload=st.binary(min_size=8, max_size=8),
       counter=st.integers(0, 14))
def test_the_documented_e2e_code_is_what_flexhil_computes(frame_id, payload, counter):
    ours, theirs = bytearray(payload), bytearray(payload)
    e2e.protect(ours, frame_id, counter)
    namespace["protect"](frame_id, theirs, counter)
    assert theirs == ours and e2e.counter_of(theirs) == counter
    assert namespace["crc_ok"](frame_id, theirs) and e2e.crc_ok(bytes(theirs), frame_id)
    assert namespace["crc_ok"](frame_id, payload) == e2e.crc_ok(payload, frame_id)


def test_the_metrics_a_sil_run_computes_are_those_documented_for_it(tmp_path):
    path = tmp_path / "t.toml"
    path.write_text(HEAD.format(duration=0.5) + '[[moves]]\nat_s = 0.1\nto_rad = 0.1\n')
    short = scenario.load(str(path))
    body = evaluate_sil(simulate(short.config(config.load()), short), short)
    documented = {name for name, m in scenario.METRICS.items() if m.computed_in != "hil"}
    assert set(body["summary"]) == documented


def _example(name: str) -> str:
    """The code of the document's example ``name`` (the block after its marker)."""
    text = CONTRACT.read_text().split(f"<!-- example: {name} -->\n```python\n")[1]
    return text.split("```")[0]


def test_the_example_python_controller_runs_in_the_sil_loop(tmp_path, monkeypatch):
    (tmp_path / "mypkg").mkdir()
    (tmp_path / "mypkg" / "passthrough.py").write_text(_example("python-controller"))
    monkeypatch.chdir(tmp_path)  # the factory is imported from the working folder
    monkeypatch.setattr(sys, "path", list(sys.path))
    path = tmp_path / "t.toml"
    path.write_text(HEAD.format(duration=1.0) + '[[moves]]\nat_s = 0.1\nto_rad = 0.1\n')
    short = scenario.load(str(path))
    cfg = short.config(config.load(overrides=[
        'controller.kind="python"', 'controller.factory="mypkg.passthrough:make"']))
    try:
        result = simulate(cfg, short)
    finally:
        for name in [m for m in sys.modules if m == "mypkg" or m.startswith("mypkg.")]:
            del sys.modules[name]
    sent, reference = result.trace["theta_m_ref_sent_rad"], result.trace["reference_rad"]
    assert sent == pytest.approx(reference) and reference[-1] == pytest.approx(0.1)


def _example_controller() -> type:
    code = _example("external-controller")
    scope: dict = {"__name__": "docs_example"}
    exec(contract.E2E_CODE, scope)
    exec(code, scope)
    return scope["PassThrough"]


@realtime("two threads of one process answer within a 2 ms tick: a loaded host (CI's parallel "
          "half) delays the answer a tick")
def test_the_example_external_controller_enables_and_drives_the_emulated_drive():
    """At the rig site (one virtual bus, no link): the drive enables on its first command, takes
    every frame, applies r, and applies the answer to tick s at tick s + 1."""
    cfg = config.load(overrides=["bus.interface=virtual", "bus.channel=test-docs-example"])
    rig_bus, controller_bus = open_bus(cfg["bus"]), open_bus(cfg["bus"])
    rows: list = []
    node = EmulatorNode(cfg, rig_bus, rows.append)
    r_rad = 0.2
    controller = _example_controller()(controller_bus, str(DBC_PATH), lambda: r_rad)
    threads = [threading.Thread(target=node.run, args=(1.0,)),
               threading.Thread(target=controller.run, args=(1.1,))]
    try:
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join(10.0)
    finally:
        rig_bus.shutdown()
        controller_bus.shutdown()
    assert node.drive.state == ENABLED and node.drive.fault_code == NO_FAULT
    assert node.checker.dropped == 0 and node.checker.counts["ok"] > 400
    taken = [row for row in rows if row.cmd_due_tick >= 0]
    assert math.isclose(taken[-1].theta_m_ref_applied_rad, r_rad, abs_tol=1e-5)
    assert abs(rows[-1].theta_m_rad - r_rad) < 0.1
    lags = sorted((row.tick - row.cmd_due_tick) % 65536 for row in taken)
    assert lags[len(lags) // 2] == 1, "the answer to tick s is applied at tick s + 1"
