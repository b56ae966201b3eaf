"""Record formats (rig.records): per-tick CSVs and bus logs read back whole, and what a process
killed mid-write leaves still read."""

from __future__ import annotations

import subprocess
import sys

import can
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from emulator.truth import TruthRow
from protocol import mf4
from protocol.errors import InputError
from protocol.frames import FrameEncoder
from rig.records import buslog, jsondoc, tickcsv


def test_a_tick_csv_reads_back_and_a_cut_last_row_is_left_out(tmp_path):
    path = tmp_path / "truth.csv"
    writer = tickcsv.TickCsvWriter(path, TruthRow._fields)
    for k in range(3):
        writer.write(TruthRow(k, k * 0.002, 1e9, 0.1, 0.1, 0.1, 0.0, 0.05, 0.1, 0.05, 1.0, 1, 0,
                              k - 1))
    writer.close()
    rows = tickcsv.read(path)
    assert list(rows) == list(TruthRow._fields)
    assert rows["tick"].tolist() == [0, 1, 2] and rows["cmd_due_tick"].tolist() == [-1, 0, 1]
    with path.open("a") as fh:
        fh.write("3,0.006,1e9,0.1,")  # the emulator killed while it wrote
    assert tickcsv.read(path)["tick"].tolist() == [0, 1, 2]


def test_json_documents_are_strict_and_a_missing_one_reads_empty(tmp_path):
    path = jsondoc.write(tmp_path / "m.json", {"a": np.float64(1.5), "b": [float("nan")],
                                               "c": float("inf")})
    assert jsondoc.read(path) == {"a": 1.5, "b": [None], "c": None}
    assert jsondoc.read(tmp_path / "none.json") == {}
    (tmp_path / "cut.json").write_text('{"a": 1')
    assert jsondoc.read(tmp_path / "cut.json") == {}


def write_log(path, n: int) -> list[can.Message]:
    log, enc, sent = buslog.BusLog(path, "vcan0"), FrameEncoder(), []
    for tick in range(n):
        frame = enc.encode("SYNC", Tick=tick)
        frame.timestamp = 1000.0 + tick * 0.002
        log.on_message_received(frame) if tick % 2 else log.sent(frame, frame.timestamp)
        sent.append(frame)
    log.stop()
    return sent


def test_a_bus_log_reads_back_with_python_can_and_counts_a_time_window(tmp_path):
    path = tmp_path / "bus.log"
    sent = write_log(path, 10)
    frames = list(buslog.frames(path))
    assert [bytes(f.data) for f in frames] == [bytes(f.data) for f in sent]
    assert [f.is_rx for f in frames] == [bool(k % 2) for k in range(10)]
    assert buslog.count_frames(path, 1000.004, 1000.010) == 4
    assert buslog.count_frames(tmp_path / "none.log", 0, 1e12) == 0


def test_a_bus_log_with_bad_lines_skips_and_counts_them(tmp_path):
    """A line cut by a killed process, or garbage, is skipped and counted; the frames around
    it are read (the whole file used to be refused)."""
    path = tmp_path / "bus.log"
    write_log(path, 5)
    lines = path.read_text().splitlines()
    lines.insert(2, "(1000.0100 vcan0 08")
    lines.insert(4, "\u00ff\u00fe not a frame")
    path.write_text("\n".join(lines) + "\n(1000.0200")
    skipped: list[int] = []
    assert len(list(buslog.frames(path, skipped))) == 5
    assert skipped == [3, 5, 8]


@settings(max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(cuts=st.lists(st.tuples(st.integers(0, 9), st.integers(0, 40)), max_size=4),
       garbage=st.lists(st.text(alphabet="()0123456789.abx vcan#R\u00ff", max_size=30)
                        | st.builds("({}) vcan0 {}#{}".format, st.sampled_from(["1000.5", "x"]),
                                    st.text("0123456789abcxR", max_size=4),
                                    st.text("0123456789abR#", max_size=6)), max_size=3))
def test_a_candump_log_counts_the_frames_its_reader_reads(tmp_path, cuts, garbage):
    """count_frames reads a candump log's stamps alone: it counts what buslog.frames reads,
    with lines cut anywhere (a killed process) and garbage between them."""
    path = tmp_path / "bus.log"
    write_log(path, 10)
    lines = path.read_text().splitlines()
    for at, length in cuts:
        lines[at] = lines[at][:length]
    path.write_text("\n".join(lines + garbage) + "\n")
    assert buslog.count_frames(path, 0.0, 2000.0) == len(list(buslog.frames(path)))


def test_a_bus_log_of_an_unknown_format_is_refused_in_one_line(tmp_path):
    with pytest.raises(InputError, match="bus log .*x\\.xyz: unknown format; use one of .log,"):
        buslog.BusLog(tmp_path / "x.xyz", "vcan0")


def test_an_mf4_log_says_which_extra_it_needs(tmp_path, monkeypatch):
    monkeypatch.setattr(mf4, "available", lambda: False)
    with pytest.raises(InputError,
                       match=r"needs the optional asammdf package: pip install 'flexhil\[mf4\]'"):
        buslog.BusLog(tmp_path / "x.mf4", "vcan0")


DEFERRED_MF4 = """
import sys
import protocol, can
assert "asammdf" not in sys.modules, "import can loaded asammdf"
from rig.records import buslog
log = buslog.BusLog(sys.argv[1], "vcan0")
log.on_message_received(can.Message(timestamp=1.7e9, arbitration_id=0x181, data=b"\\x01\\x02"))
log.stop()
print([(f.arbitration_id, bytes(f.data)) for f in buslog.frames(sys.argv[1])])
"""


@pytest.mark.skipif(not mf4.available(), reason="asammdf (optional) not installed")
def test_python_can_loads_without_asammdf_and_an_mf4_log_still_works(tmp_path):
    """asammdf (0.8 s) is left out of every process's start; a bus log named .mf4 loads it and
    python-can's MF4 writer and reader work after all."""
    done = subprocess.run([sys.executable, "-c", DEFERRED_MF4, str(tmp_path / "bus.mf4")],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[(385, b'\\x01\\x02')]"


MF4 = pytest.param(".mf4", 1e-6, marks=pytest.mark.skipif(
    not mf4.available(), reason="asammdf (optional) not installed"))


@pytest.mark.parametrize("suffix, stamp_tol_s", [(".log", 1e-6), (".blf", 1e-6), (".trc", 1e-6),
                                                 (".asc", 1e-3), MF4])
def test_each_bus_log_format_reads_back_frames_directions_and_wall_times(tmp_path, suffix,
                                                                          stamp_tol_s):
    """``hil run --bus-log NAME``'s formats: what the gateway writes (rx heard, tx sent) reads
    back with the same ids, bytes, direction and wall-clock stamps (.asc keeps its start to the
    millisecond), so the evaluation counts the scenario's frames in any of them."""
    path = tmp_path / f"bus{suffix}"
    log = buslog.BusLog(path, "vcan0")
    t0 = 1.7e9 + 0.1234567
    sent = [can.Message(timestamp=t0 + k * 0.002, arbitration_id=0x80 + k % 3,
                        data=bytes([k, 0xA5, k * 7 % 256, 0, 1, 2, 3, 0xFF]), is_extended_id=False)
            for k in range(20)]
    for k, frame in enumerate(sent):
        log.on_message_received(frame) if k % 2 else log.sent(frame, frame.timestamp)
    log.stop()
    back = list(buslog.frames(path))
    assert [(f.arbitration_id, bytes(f.data)) for f in back] == \
        [(f.arbitration_id, bytes(f.data)) for f in sent]
    assert [f.is_rx for f in back] == [bool(k % 2) for k in range(20)]
    assert max(abs(b.timestamp - s.timestamp) for b, s in zip(back, sent, strict=True)) \
        <= stamp_tol_s
    window = (t0 + 0.0045, t0 + 0.0205)  # frames 3..10, clear of the stamps' tolerance
    assert buslog.count_frames(path, *window) == 8
