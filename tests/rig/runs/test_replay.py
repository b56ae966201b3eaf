"""``hil replay`` (rig.runs.replay, rig.cli.replay): finding each step's DRIVE_CMD in a bus log,
the record's ticks on the log's, the events file; and a recording made by the real
ControllerNode (fits in a worker thread, so at ticks no replay could guess) around the SIL plant,
written as a run folder with a restamped bus log: it replays to the very same set points, a
tuning change or the fits run inline do not."""

from __future__ import annotations

import shutil
import time
from collections import deque
from pathlib import Path

import can
import numpy as np
import pytest
import tomli_w
from hypothesis import given
from hypothesis import strategies as st

from controller.core import ControllerCore
from controller.node import ControllerNode, StepRow
from emulator.drive import DISABLED, ENABLED, FAULT
from emulator.plant import FlexibleLinkPlant, PlantParams
from emulator.sensors import Encoder, GaugeAmplifier
from protocol.errors import InputError
from protocol.frames import TICK_STAMP_MODULO, FrameChecker, FrameEncoder, restamp
from protocol.timing import TS_S
from rig.cli.controller import EVENT_COLUMNS
from rig.cli.main import main
from rig.cli.summary import INCOMPLETE
from rig.records import logs, tickcsv
from rig.records.buslog import BusLog
from rig.records.tickcsv import TickCsvWriter
from rig.runs import replay as replay_module
from rig.runs.replay import (
    CommandMatcher,
    full_ticks,
    holds_before,
    read_events,
    replay,
    run_config,
)
from tests.controller.sil import load_cfg

M = TICK_STAMP_MODULO
ROUND_TRIP = 231  # ticks from a step's tick to the due tick its command is restamped with
FIRST_TICK = M - 300  # the record's 16-bit ticks wrap during the recording
TAKE_OVER_S, MOVE_S, RECORD_S, HOLD_S = 0.1, 0.3, 3.0, 2.8
ENGAGED_S = 0.05  # the drive reports ENABLED from here (DISABLED before)
FAULT_S, BACK_S, R_BACK = (1.5, 1.6), 2.1, -0.2  # FAULT, then the reference moved, then ENABLED
LINK_DELAY_S = 0.46


# -- plain numbers ------------------------------------------------------------------------------

def test_each_step_finds_its_command_past_holds_and_a_lost_one() -> None:
    ticks = np.arange(100, 110)
    sent = np.array([0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0])
    due, value = [], []
    for k, u in zip(ticks, sent, strict=True):
        if k == 103:
            continue  # lost on the link
        if k == 106:  # two held outputs (the value before) stamped with the ticks after 105
            due += [106 + ROUND_TRIP, 107 + ROUND_TRIP]
            value += [0.6, 0.6]
        due.append(k + ROUND_TRIP)
        value.append(u)
    index, trip = CommandMatcher(np.array(due), np.array(value)).match(ticks, sent)
    assert index.tolist() == [0, 1, 2, -1, 3, 4, 7, 8, 9, 10]
    assert set(trip[index >= 0].tolist()) == {ROUND_TRIP}
    assert holds_before(index) == {6: [5, 6]}


def test_commands_restamped_late_are_their_steps_not_held_outputs() -> None:
    """Steps 106 and 107 answered late: the gateway restamped their commands 500 ticks later
    than the round trip, in the log between 105's and 108's. They are those steps' commands
    (a held output would repeat 105's value), not held outputs and not lost."""
    ticks = np.arange(100, 112)
    sent = np.round(0.1 * (ticks - 99), 5)
    due = ticks + ROUND_TRIP
    due[6:8] += 500
    index, trip = CommandMatcher(due, sent.copy()).match(ticks, sent)
    assert index.tolist() == list(range(12))
    assert trip.tolist() == [ROUND_TRIP] * 6 + [ROUND_TRIP + 500] * 2 + [ROUND_TRIP] * 4
    assert holds_before(index) == {}


def test_a_new_round_trip_is_found_and_confirmed() -> None:
    """A delay jump: the round trip grows by 50 ticks from step 20 on; the set points at rest
    repeat, so only the next steps' commands tell the new round trip."""
    ticks = np.arange(1000, 1060)
    sent = np.where(ticks < 1030, 0.25, np.round(0.25 + 1e-4 * (ticks - 1030), 5))
    due = np.where(ticks < 1020, ticks + ROUND_TRIP, ticks + ROUND_TRIP + 50)
    index, trip = CommandMatcher(due, sent).match(ticks, sent)
    assert index.tolist() == list(range(60))
    assert trip[:20].tolist() == [ROUND_TRIP] * 20
    assert trip[20:].tolist() == [ROUND_TRIP + 50] * 40
    assert holds_before(index) == {}


def test_a_command_never_on_the_bus_is_not_taken_from_another() -> None:
    ticks = np.arange(10)
    sent = np.linspace(0.0, 0.9, 10)
    index, _ = CommandMatcher(ticks[:5] + 7, sent[:5]).match(ticks, sent)
    assert index.tolist() == [0, 1, 2, 3, 4] + [-1] * 5


def test_record_ticks_are_unwrapped_onto_the_log_where_the_sensors_agree() -> None:
    """Two ticks of the log have the record's first low 16 bits (65536 apart): the one whose
    sensors the record has is taken, and the record's ticks wrap after it."""
    first = 5 * M - 3
    sensors = {first - M: (0.0, 0.0), first: (0.1, 0.01)}
    ticks = np.array([M - 3, M - 2, M - 1, 0, 3])
    full = full_ticks(ticks, np.array([0.1] * 5), np.array([0.01] * 5), sensors, "c")
    assert full.tolist() == [first, first + 1, first + 2, first + 3, first + 6]
    with pytest.raises(InputError, match="not the same run"):
        full_ticks(ticks, np.array([0.2] * 5), np.array([0.01] * 5), sensors, "c")


def test_events_file_a_cut_last_row_is_left_out(tmp_path: Path) -> None:
    path = tmp_path / "events.csv"
    path.write_text("core_tick,event\n10,taken\n12,applied\n40,reference\n41,tak")
    assert read_events(path) == [(10, "taken"), (12, "applied"), (40, "reference")]
    path.write_text("core_tick,event\n10,taken\nx,applied\n12,applied\n")
    with pytest.raises(InputError, match="line 3"):
        read_events(path)


@given(st.lists(st.text(alphabet="0123456789²٣,abcdefilnprtk\"'- \x00", max_size=14),
                max_size=6))
def test_any_events_file_reads_or_is_one_input_error(tmp_path_factory, lines) -> None:
    path = tmp_path_factory.mktemp("ev") / "events.csv"
    path.write_text("core_tick,event\n" + "\n".join(lines))
    try:
        events = read_events(path)
    except InputError as err:
        assert "\n" not in str(err)
    else:
        assert all(isinstance(t, int) and e for t, e in events)


def test_keys_added_since_the_run_take_their_defaults_and_other_kinds_are_refused(
        tmp_path: Path) -> None:
    cfg = load_cfg()
    del cfg["controller"]["kind"]
    (tmp_path / "config.toml").write_text(tomli_w.dumps(cfg))
    data, filled = run_config(tmp_path / "config.toml", ["tuning.crossover_ratio=1.3"])
    assert filled == ["controller.kind"] and data["controller"]["kind"] == "builtin"
    assert data["tuning"]["crossover_ratio"] == 1.3
    cfg["controller"]["kind"] = "external"
    (tmp_path / "config.toml").write_text(tomli_w.dumps(cfg))
    with pytest.raises(InputError, match="builtin controller only"):
        run_config(tmp_path / "config.toml")


# -- a recording by the real node ---------------------------------------------------------------

def _frames_in(bus: can.BusABC) -> list[can.Message]:
    out = []
    while (msg := bus.recv(0.0)) is not None:
        out.append(msg)
    return out


def record_run(folder: Path) -> None:
    """A run folder as hil run writes it, of a ControllerNode stepping on the SIL plant's sensors
    (sent as ENCODER/GAUGE frames, decoded as the node would get them) through a link delay:
    a stand-in reference, then 0, a move to 0.5 rad, one held output; its DRIVE_CMDs restamped
    ROUND_TRIP ticks on as the gateway does, the bus log written as the gateway writes it. The
    steps keep the rig's 2 ms pace, so the fit thread gets the time it has on the rig (unpaced,
    a loaded host finished the loop with only a few fits taken)."""
    cfg = load_cfg(estimator__fit_runner="thread")
    plant = FlexibleLinkPlant(PlantParams.from_config(cfg), TS_S)
    plant.reset()
    enc, amp = Encoder.from_config(cfg), GaugeAmplifier.from_config(cfg)
    channel = f"replay-{id(folder)}"
    node_bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    rig_bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    steps = TickCsvWriter(folder / "controller-1.csv", StepRow._fields)
    events = TickCsvWriter(folder / "controller-1-events.csv", EVENT_COLUMNS)
    log = BusLog(folder / "bus.log", "vcan0")
    r: list[float | None] = [None]
    node = ControllerNode(cfg, node_bus, ControllerCore.from_config(cfg), lambda: r[0],
                          record=steps.write, record_event=lambda t, e: events.write((t, e)))
    frames, checker = FrameEncoder(), FrameChecker()
    line = deque([0.0] * round(LINK_DELAY_S / TS_S))
    start = time.perf_counter()
    drive_hold: float | None = None
    try:
        for n in range(round(RECORD_S / TS_S)):
            k, t = FIRST_TICK + n, n * TS_S
            time.sleep(max(0.0, start + t - time.perf_counter()))  # the rig's pace: fits keep up
            r[0] = (None if t < TAKE_OVER_S else 0.0 if t < MOVE_S else
                    0.5 if t < FAULT_S[1] else R_BACK)
            state = (ENABLED if ENGAGED_S <= t < FAULT_S[0] or t >= BACK_S
                     else FAULT if t >= FAULT_S[0] else DISABLED)
            node.commander.on_status(state)  # the drive: it holds the arm unless ENABLED
            drive_hold = plant.theta_m if state != ENABLED and drive_hold is None else (
                None if state == ENABLED else drive_hold)
            sensed = [frames.encode("SYNC", Tick=k),
                      frames.encode("ENCODER", ThetaM=enc.read(plant.theta_m), Tick=k % M),
                      frames.encode("GAUGE", GaugeTorque=amp.read(plant.gauge_torque)[0],
                                    Tick=k % M)]
            for frame in sensed:
                log.sent(frame, t)
            sig = [checker.check(f).signals for f in sensed[1:]]
            node._step(k % M, sig[0]["ThetaM"], sig[1]["GaugeTorque"], node._t0 + t)
            node.fits.poll()
            if n == round(HOLD_S / TS_S):
                node._keep_alive(node._t0 + t + 1.0, idle=True)  # stale sensors: a held output
            for cmd in _frames_in(rig_bus):
                if restamp(cmd, (int.from_bytes(cmd.data[6:8], "little") + ROUND_TRIP) % M) \
                        is not None:
                    log.sent(cmd, t)
            held = node.core.hold()
            line.append(0.0 if held != held else held)
            commanded = line.popleft()
            plant.step(commanded if drive_hold is None else drive_hold)
            amp.advance(TS_S)
    finally:
        node.fits.close()
        for closing in (steps, events, log):
            closing.stop() if closing is log else closing.close()
        node_bus.shutdown()
        rig_bus.shutdown()
    (folder / "config.toml").write_text(tomli_w.dumps(cfg))


@pytest.fixture(scope="module")
def recorded(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("run")
    record_run(folder)
    return folder


def test_the_node_records_the_fits_and_the_reference_take_over(recorded: Path) -> None:
    events = read_events(recorded / "controller-1-events.csv")
    kinds = [e for _, e in events]
    assert kinds.count("reference") == 1 and kinds.count("taken") > 10
    assert kinds.count("applied") >= kinds.count("taken") - 1
    late = [b[0] - a[0] for a, b in zip(events, events[1:], strict=False)
            if (a[1], b[1]) == ("taken", "applied")]
    assert max(late) > 0, "the worker's results come back ticks later"


def test_a_recording_replays_to_the_very_same_set_points(recorded: Path) -> None:
    out = replay(recorded)
    steps = round(RECORD_S / TS_S)
    assert out.steps == steps and out.not_on_bus == 0
    assert len(out.tick) == steps + 1 and sum(out.held) == 1
    assert min(out.tick) < M < max(out.tick), "the ticks wrapped"
    assert out.sensor_mismatches == out.schedule_mismatches == 0
    assert out.first_beyond(0.0) is None, out.delta.max()
    assert np.ptp(out.recorded) > 0.4, "a move was replayed"


def test_the_node_tracks_the_held_arm_and_takes_over_without_a_jump(recorded: Path) -> None:
    """While the drive is not engaged the node sends θm (what the drive holds); after the fault,
    during which the operator's reference moved 0.3 rad, the set point goes there by a blend,
    not a step (a step would fault the drive on FOLLOWING_ERROR or throw the arm)."""
    rows = tickcsv.read(recorded / "controller-1.csv")
    t, engaged = rows["t_s"] - rows["t_s"][0], rows["engaged"]
    sent, theta = rows["theta_m_ref_sent_rad"], rows["theta_m_rad"]
    off = engaged == 0
    assert off[t < ENGAGED_S].all() and off[(t > FAULT_S[0]) & (t < BACK_S)].all()
    assert not off[(t > ENGAGED_S + 0.01) & (t < FAULT_S[0])].any()
    assert np.abs(sent[off] - theta[off]).max() < 1e-4, "tracking sends the held θm"
    back, start = t >= BACK_S, theta[t >= BACK_S][0]
    first = sent[back][:10].mean()  # 20 ms in: a step would be at R_BACK already
    assert abs(first - start) < 0.1 and abs(start - R_BACK) > 0.5, "no bump at the enable"
    half = BACK_S + abs(start - R_BACK) / load_cfg()["controller"]["takeover_speed_rad_s"] / 2
    middle = sent[(t >= half - 0.02) & (t < half + 0.02)].mean()  # the blend half done
    assert min(start, R_BACK) + 0.05 < middle < max(start, R_BACK) - 0.05, "a blend, not a step"
    end = sent[t > HOLD_S - 0.05][:10].mean()  # the blend just over, the loop still on its way
    assert (start - end) / (start - R_BACK) > 0.6, "and it goes there"


def test_a_tuning_change_diverges(recorded: Path) -> None:
    out = replay(recorded, ["tuning.crossover_ratio=1.3"])
    first = out.first_beyond(1e-9)
    assert first is not None and out.delta.max() > 1e-3


def test_a_set_point_where_the_recording_sent_none_diverges(recorded: Path, tmp_path) -> None:
    """A build that commands where the recorded one sent nothing is a divergence too."""
    folder = tmp_path / "run"
    shutil.copytree(recorded, folder)
    lines = (folder / "controller-1.csv").read_text().splitlines()
    column = lines[0].split(",").index("theta_m_ref_sent_rad")
    row = lines[400].split(",")
    row[column] = "nan"
    lines[400] = ",".join(row)
    (folder / "controller-1.csv").write_text("\n".join(lines) + "\n")
    out = replay(folder)
    first = out.first_beyond(1e-9)
    assert first is not None and np.isnan(out.recorded[first]), "not left out as not on the bus"


def test_fits_computed_inline_instead_of_at_the_recorded_ticks_diverge(recorded: Path) -> None:
    """What recording the fit ticks buys: the same build with each fit applied at the tick it
    was taken (the SIL's way, all a replay without the record could do) does not repeat it."""
    assert replay(recorded, ["estimator.fit_runner=inline"]).first_beyond(1e-9) is not None


def test_the_command_exits_0_1_and_2(recorded: Path, tmp_path: Path, capsys) -> None:
    assert main(["replay", str(recorded)]) == 0
    assert "match" in capsys.readouterr().out
    plot = tmp_path / "diff.png"
    assert main(["replay", str(recorded), "--set", "tuning.crossover_ratio=1.3",
                 "--plot", str(plot)]) == 1
    assert "DIVERGED: first at tick" in capsys.readouterr().out and plot.stat().st_size > 0
    (tmp_path / "sil").mkdir()
    for argv, named in ((["replay", str(tmp_path / "sil")], "controller-1.csv"),
                        (["replay", str(tmp_path / "none")], "no such folder"),
                        (["replay", str(recorded), "--tolerance", "-1"], "--tolerance"),
                        (["replay", str(recorded), "--set", "tuning.nope=1"], "tuning.nope")):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert named in err and "\n" not in err and err.startswith("error: ")


def test_a_folder_missing_a_file_names_it(recorded: Path, tmp_path: Path, capsys) -> None:
    for missing in ("controller-1-events.csv", "config.toml", "bus.log"):
        folder = tmp_path / missing
        folder.mkdir()
        for item in recorded.iterdir():
            if item.name != missing:
                (folder / item.name).write_bytes(item.read_bytes())
        assert main(["replay", str(folder)]) == 2
        err = capsys.readouterr().err.strip()
        assert str(folder / missing) in err and "\n" not in err


def test_a_replay_that_raises_logs_its_traceback_and_exits_3(recorded: Path, tmp_path: Path,
                                                             monkeypatch, capsys) -> None:
    """A bug in the replay (here its matching of held outputs raises): one line on stderr naming
    logs/replay.log of the folder, which holds the traceback; the run's own files untouched."""
    folder = tmp_path / "run"
    shutil.copytree(recorded, folder)
    before = {p.name: p.read_bytes() for p in folder.iterdir()}

    def broken(index: np.ndarray) -> dict[int, list[int]]:
        raise KeyError("a held output without its step")

    monkeypatch.setattr(replay_module, "holds_before", broken)
    assert main(["replay", str(folder)]) == INCOMPLETE == 3
    err = capsys.readouterr().err
    log = folder.resolve() / logs.REPLAY_LOG
    assert err.splitlines() == [
        f"error: replay failed: KeyError: 'a held output without its step' (at test_replay.py:"
        f"{broken.__code__.co_firstlineno + 1} in broken); traceback in {log}"]
    text = log.read_text()
    assert "replay failed:\nTraceback (most recent call last):" in text
    assert "in replay\n" in text and text.rstrip().endswith(
        "KeyError: 'a held output without its step'")
    assert {p.name: p.read_bytes() for p in folder.iterdir() if p.is_file()} == before
