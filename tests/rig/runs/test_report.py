"""What the report's adaptation figure centres on (rig.runs.report.adaptation_windows)."""

from rig.runs.report import adaptation_windows

MOVES = [{"start_s": 1.0, "target_rad": 0.5}, {"start_s": 12.0, "target_rad": 0.0}]


def test_plant_and_link_events_are_the_windows_when_there_are_any() -> None:
    events = [{"at_s": 15.0, "kind": "delay", "value": 0.56},
              {"at_s": 8.0, "kind": "link_cut", "value": 0.3}]
    assert adaptation_windows(events, MOVES) == events[:1]


def test_without_them_each_move_is_a_window() -> None:
    got = adaptation_windows([{"at_s": 8.0, "kind": "link_cut", "value": 0.3}], MOVES)
    assert got == [{"at_s": 1.0, "kind": "move", "value": 0.5},
                   {"at_s": 12.0, "kind": "move", "value": 0.0}]
