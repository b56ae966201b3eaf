"""Scenario files are validated strictly (rig.scenario): unknown tables and keys, event values
outside the fault registry's ranges, non-finite numbers and a scenario that cannot fail are
errors that name the file, the key and the rule."""

from __future__ import annotations

import subprocess
import sys

import pytest
from hypothesis import given
from hypothesis import strategies as st

from protocol.errors import ScenarioError
from rig import scenario
from tests.conftest import REPO

HEAD = '[scenario]\nname = "t"\nduration_s = 5.0\n'
MOVE = "[[moves]]\nat_s = 1.0\nto_rad = 0.5\n"
EXPECT = '[[expect]]\nmetric = "moves.overshoot_pct_max"\nop = "<="\nbound = 5.0\n'


def load(tmp_path, text: str) -> scenario.Scenario:
    path = tmp_path / "t.toml"
    path.write_text(text)
    return scenario.load(str(path))


@pytest.mark.parametrize("text, message", [
    (HEAD + MOVE + EXPECT.replace("[[expect]]", "[[expects]]"),
     "t.toml: expects = (table): unknown table (did you mean expect?)"),
    (HEAD + MOVE.replace("to_rad", "to_rads") + EXPECT,
     "t.toml: moves[0].to_rads = 0.5: unknown key (did you mean to_rad?)"),
    (HEAD + 'colour = "red"\n' + MOVE + EXPECT, 't.toml: scenario.colour = "red": unknown key'),
    (HEAD + '[config]\n"plant.payload_g" = 50\n' + MOVE + EXPECT,
     "t.toml: config.plant.payload_g = 50: unknown key (did you mean plant.payload_kg?)"),
    (HEAD + "[moves]\nat_s = 1.0\nto_rad = 0.5\n" + EXPECT,
     "t.toml: moves = (table): must be written [[moves]]"),
    (HEAD + MOVE + '[[events]]\nat_s = 2.0\nkind = "payload"\nvalue = 0\n' + EXPECT,
     "t.toml: events[0].value = 0.0: payload_kg must be in [0.001, 10]"),
    (HEAD + MOVE + '[[events]]\nat_s = 2.0\nkind = "delay"\nvalue = -3\n' + EXPECT,
     "t.toml: events[0].value = -3.0: delay_s must be in [0, 5]"),
    (HEAD + MOVE + '[[events]]\nat_s = 2.0\nkind = "link_cut"\nvalue = -1\n' + EXPECT,
     "t.toml: events[0].value = -1.0: cut_s must be in [0.001, 60]"),
    (HEAD + MOVE + '[[events]]\nat_s = 2.0\nkind = "corrupt"\nvalue = 5\n' + EXPECT,
     "t.toml: events[0].frame_id = (missing): a corrupt event needs one"),
    (HEAD + MOVE.replace("0.5", "inf") + EXPECT,
     "t.toml: moves[0].to_rad = inf: must be a finite number"),
    (HEAD + MOVE + EXPECT.replace("moves.overshoot_pct_max", "moves.overshoot_max"),
     "unknown metric (see rig.scenario.METRICS) (did you mean moves.overshoot_pct_max?)"),
])
def test_a_bad_scenario_names_the_key_and_the_rule(tmp_path, text, message):
    with pytest.raises(ScenarioError) as err:
        load(tmp_path, text)
    assert message in str(err.value)


def test_every_fault_kind_can_be_scripted(tmp_path):
    events = "".join(f'[[events]]\nat_s = 2.0\nkind = "{kind}"\nvalue = {value}\n'
                     for kind, value in (("loss", 0.1), ("jitter", 0.01), ("return_delay", 0.1),
                                         ("gauge_noise", 0.002)))
    corrupt = '[[events]]\nat_s = 3.0\nkind = "corrupt"\nvalue = 5\nframe_id = 0x181\n'
    scen = load(tmp_path, HEAD + MOVE + events + corrupt + EXPECT)
    assert [e.kind for e in scen.events][-1] == "corrupt" and scen.events[-1].frame_id == 0x181


@given(key=st.text(alphabet="abcdefghijklmnopqrstuvwxyz_", min_size=1, max_size=12))
def test_any_key_a_move_does_not_know_is_refused(key):
    import tempfile
    from pathlib import Path

    if key in scenario.TABLES["moves"]:
        return
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "t.toml"
        path.write_text(HEAD + MOVE + f"{key} = 1.0\n" + EXPECT)
        with pytest.raises(ScenarioError, match=f"moves\\[0\\]\\.{key} = 1.0: unknown key"):
            scenario.load(str(path))


def test_a_scenario_without_expectations_is_refused_unless_asked_for(tmp_path):
    path = tmp_path / "t.toml"
    path.write_text(HEAD + MOVE)
    hil = [sys.executable, "-m", "rig.cli.main", "sim", str(path), "--runs", str(tmp_path)]
    refused = subprocess.run(hil, cwd=REPO, capture_output=True, text=True, timeout=120)
    assert refused.returncode == 2 and refused.stderr.strip() == (
        "error: scenario t: expect = (none): no expectation for sil: nothing can pass or fail; "
        "add [[expect]] bounds, or run it with --no-expectations")
    ran = subprocess.run([*hil, "--no-expectations"], cwd=REPO, capture_output=True, text=True,
                         timeout=120)
    assert ran.returncode == 0, ran.stderr
    assert list(tmp_path.glob("t-sil-*/metrics.json"))


@given(st.lists(st.tuples(st.floats(0.0, 2.0), st.floats(-3.0, 3.0), st.floats(0.0, 0.5),
                          st.sampled_from(scenario.SHAPES)), max_size=4),
       st.sampled_from([0.002, 0.01, 0.03]))
def test_reference_samples_are_the_references_of_each_sample(moves, ts_s):
    """Moves in any order (reference() reads them in file order), steps among them."""
    scen = scenario.Scenario(name="t", description="", duration_s=3.0, overrides={}, compare={},
                             moves=tuple(scenario.Move(*m) for m in moves))
    n = round(3.0 / ts_s)
    assert scen.reference_samples(n, ts_s) == [scen.reference(k * ts_s) for k in range(n)]
