"""The rig's records over Zenoh (rig.records.serve): real sessions, a folder of records, queries
by rig-time window; and the window itself, property-based."""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol.errors import LinkError
from protocol.link import LinkKeys
from rig.records.serve import RecordServer, fetch, read_window, rows, stamp_of, tick_of

KEYS = LinkKeys("bench1")


def truth_csv(ticks: range) -> str:
    return "tick,t_s,theta_t_rad\n" + "".join(f"{k},{k * 0.002:.3f},{k * 1e-3}\n" for k in ticks)


def _window_of(text: str, key, low, high) -> str:
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "records"
        path.write_text(text)
        return read_window(path, key, low, high, header=key is tick_of).decode()


@settings(max_examples=200, deadline=None)
@given(st.lists(st.integers(0, 10_000), unique=True), st.integers(-5, 10_005) | st.none(),
       st.integers(-5, 10_005) | st.none())
def test_the_window_keeps_exactly_the_rows_in_it(ticks, low, high):
    ticks = sorted(ticks)
    text = "tick,x\n" + "".join(f"{k},{k}\n" for k in ticks)
    got = _window_of(text, tick_of, low, high).splitlines()
    assert got[0] == "tick,x"
    assert [int(line.split(",")[0]) for line in got[1:]] == \
        [k for k in ticks if (low is None or k >= low) and (high is None or k <= high)]


def test_a_row_being_written_is_left_out():
    assert _window_of("tick,x\n1,a\n2,b\n3", tick_of, None, None) == "tick,x\n1,a\n2,b\n"
    assert _window_of("tick,x\n1,a\n2,b\n3", tick_of, 2, None) == "tick,x\n2,b\n"


def test_a_console_fetches_a_rig_time_window(zenoh_pair, tmp_path: Path):
    rig, console = zenoh_pair
    (tmp_path / "truth.csv").write_text(truth_csv(range(0, 5000)))
    (tmp_path / "gateway.json").write_text(json.dumps({"counts": {"forwarded": 7}}))
    (tmp_path.parent / "secret.txt").write_text("not a record")
    server = RecordServer(rig, KEYS, tmp_path).start()
    try:
        got = rows(fetch(console, KEYS, "truth.csv", 1200, 1299))
        assert [int(r["tick"]) for r in got] == list(range(1200, 1300))
        assert got[0]["t_s"] == "2.400"
        assert len(rows(fetch(console, KEYS, "truth.csv", from_tick=4990))) == 10
        summary = json.loads(fetch(console, KEYS, "gateway.json"))
        assert summary["counts"]["forwarded"] == 7
        with pytest.raises(LinkError, match="no file 'nothing.csv'"):
            fetch(console, KEYS, "nothing.csv")
        with pytest.raises(LinkError, match="no rig answered"):  # one level only: not served
            fetch(console, KEYS, "../secret.txt", timeout_s=0.5)
        with pytest.raises(LinkError, match="no file '../secret.txt'"):
            server.answer("../secret.txt", None, None)
        replies = list(console.get("hil/bench1/records/truth.csv?from_tick=x", timeout=5))
        assert len(replies) == 1 and replies[0].err is not None
        said = bytes(replies[0].err.payload.to_bytes()).decode()
        assert "from_tick = 'x': must be an integer tick" in said, said
        assert server.queries == 5
    finally:
        server.close()
    with pytest.raises(LinkError, match="no rig answered"):
        fetch(console, KEYS, "truth.csv", timeout_s=0.5)


def truth_with_walls(ticks: range, wall0: float) -> str:
    return "tick,t_s,wall_s\n" + "".join(f"{k},{k * 0.002:.3f},{wall0 + k * 0.002:.6f}\n"
                                         for k in ticks)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(0, 100), unique=True), st.floats(-1, 101), st.floats(-1, 101))
def test_the_wall_window_keeps_exactly_the_frames_in_it(stamps, low, high):
    stamps = sorted({float(f"{t:.6f}") for t in stamps})
    text = "".join(f"({t:.6f}) can0 010#00\n" for t in stamps) + "not a frame\n"
    got = _window_of(text, stamp_of, low, high).splitlines()
    assert [float(line[1:line.index(")")]) for line in got] == \
        [t for t in stamps if low <= t <= high]


def test_a_bus_log_is_windowed_by_the_ticks_wall_times(zenoh_pair, tmp_path: Path):
    rig, console = zenoh_pair
    wall0 = 1.7e9
    (tmp_path / "truth.csv").write_text(truth_with_walls(range(0, 1000), wall0))
    (tmp_path / "bus.log").write_text("".join(f"({wall0 + k * 0.002 + 1e-4:.6f}) can0 010#00\n"
                                              for k in range(0, 1000)))
    server = RecordServer(rig, KEYS, tmp_path).start()
    try:
        got = fetch(console, KEYS, "bus.log", 100, 199).decode().splitlines()
        # a frame stamped just after its tick's wall time: that of tick 199 is past the window
        assert len(got) == 99 and got[0].startswith(f"({wall0 + 0.2001:.6f})")
        assert len(fetch(console, KEYS, "bus.log").decode().splitlines()) == 1000
    finally:
        server.close()
