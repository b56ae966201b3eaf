"""``hil replay RUN_FOLDER``: the current controller build on a HIL run's recorded inputs, its set
points θm* [rad] diffed against the DRIVE_CMDs the rig bus carried (DESIGN §6: the regression
check of a controller change without a rig).

What the replay feeds the controller, the least that makes it repeat the recorded process:

- the sensors (θm [rad], Γ̂ [N·m]) of each step: the bus log's ENCODER and GAUGE frames of the
  step's tick (the controller record's own copy only anchors its ticks on the log's, and is
  cross-checked);
- from the controller's record (``controller-N.csv``, controller.node.StepRow): the ticks it
  stepped, in their order, hence the gaps it filled or coasted (controller.node's rule), and the
  operator's tip reference of each step (the console's timing is not the controller's to replay);
- whether the drive was engaged at each step (the core tracked the held arm when not, and the
  current build's take-over, controller.takeover, runs again on it);
- from its events (``controller-N-events.csv``): each delay fit taken and its result applied at
  the core tick they were in the recording (the fit itself is computed again, inline, by the
  current build), a failed fit worker (fits inline from then), and the operator's first
  reference (before it the arm was held where it was found);
- the held outputs sent while the sensors were stale: the DRIVE_CMDs of the log between two
  steps' commands, stamped as controller.node stamps them.

The set points go through the controller's SetPointLimiter and the DBC encoding of ThetaMRef, as
sent. Each is compared with the DRIVE_CMD of the log that carried it, found as rig.runs.commands
says; a command not on the bus (lost on the link, still on its way when the log ended) is not
compared.

A run with a controller restart has several segments (controller-1, -2, ...): each is replayed
from a fresh controller, as its process started; a killed controller's record ends at its last
flushed row.
"""

from __future__ import annotations

import csv
import math
import tomllib
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from controller.commander import SetPointLimiter
from controller.core import ControllerCore
from controller.fitting import APPLIED, FAILED, FIT_EVENTS, TAKEN
from controller.gaps import MAX_COAST_TICKS, MAX_FILL_TICKS
from controller.node import REFERENCE
from controller.takeover import TakeOver
from protocol.errors import InputError
from protocol.frames import TICK_STAMP_MODULO, FrameChecker, Layout, message, stamp_offset
from protocol.timing import TS_S
from rig import config, defaults
from rig.records import buslog, jsondoc, tickcsv
from rig.runs.commands import CommandMatcher, holds_before

EVENTS = (*FIT_EVENTS, REFERENCE)
STEP_COLUMNS = ("tick", "reference_rad", "theta_m_ref_sent_rad", "theta_m_rad", "gauge_nm",
                "core_tick")
DRIVE_CMD = message("DRIVE_CMD")
READ_FRAMES = {message(n).frame_id: n for n in ("SYNC", "ENCODER", "GAUGE", "DRIVE_CMD")}


# -- the recording ------------------------------------------------------------------------------

@dataclass
class BusRecord:
    """What the bus log holds for a replay: sensors by full tick, DRIVE_CMDs in log order with
    their due tick (full count) and set point [rad]."""

    sensors: dict[int, tuple[float, float]]
    due: np.ndarray
    value: np.ndarray


@dataclass
class Segment:
    """One controller process: its step record (STEP_COLUMNS arrays) and events."""

    name: str
    steps: dict[str, np.ndarray]
    events: list[tuple[int, str]]


def read_bus(path: Path) -> BusRecord:
    """The ENCODER, GAUGE and DRIVE_CMD frames of a bus log that pass their DBC checks (length,
    CRC, range; not the counter, which a restarted sender starts again), stamps unwrapped to full
    tick counts along the rig's SYNC and sensor ticks."""
    checker = FrameChecker()
    encoder: dict[int, float] = {}
    gauge: dict[int, float] = {}
    due: list[int] = []
    value: list[float] = []
    latest: int | None = None
    for frame in buslog.frames(path):
        if frame.arbitration_id not in READ_FRAMES:
            continue
        checked = checker.check(frame)
        sig = checked.signals
        if not sig:
            continue
        stamp = int(sig["SyncTick" if checked.name == "DRIVE_CMD" else "Tick"])
        full = stamp if latest is None else latest + stamp_offset(stamp, latest)
        if checked.name == "DRIVE_CMD":
            due.append(full)
            value.append(sig["ThetaMRef"])
            continue
        latest = full if latest is None else max(latest, full)
        if checked.name == "ENCODER":
            encoder.setdefault(full, sig["ThetaM"])
        elif checked.name == "GAUGE":
            gauge.setdefault(full, sig["GaugeTorque"])
    sensors = {t: (theta, gauge[t]) for t, theta in encoder.items() if t in gauge}
    return BusRecord(sensors, np.array(due, dtype=np.int64), np.array(value))


def read_events(path: Path) -> list[tuple[int, str]]:
    """(core tick, event) rows of a controller's events CSV; a cut last row is left out."""
    try:
        with path.open(newline="") as fh:
            rows = list(csv.reader(fh))[1:]
    except (OSError, UnicodeDecodeError, csv.Error) as err:
        raise InputError(f"{path}: not a readable events CSV ({err})") from None
    out = []
    for line, row in enumerate(rows, start=2):
        if len(row) == 2 and row[0].isascii() and row[0].isdigit() and row[1] in EVENTS:
            out.append((int(row[0]), row[1]))
        elif line <= len(rows):  # the last row may be cut by a killed controller
            raise InputError(f"{path}: line {line}: {','.join(row)!r}: expected "
                             f"core_tick,event with event one of {', '.join(EVENTS)}")
    return out


def run_files(folder: Path) -> tuple[Path, Path, list[Segment]]:
    """The configuration, bus log and controller segments of a HIL run folder; InputError naming
    the first file that is missing."""
    if not folder.is_dir():
        what = "not a folder" if folder.exists() else "no such folder"
        raise InputError(f"{folder}: {what}; expected a run folder written by hil run")
    first = folder / "controller-1.csv"
    if not first.is_file():
        raise InputError(f"{first}: missing; {folder} is not a HIL run folder (hil run writes "
                         f"it; hil sim does not)")
    cfg = _need(folder / "config.toml")
    bus_log = _bus_log(folder)
    segments = []
    n = 1
    while (folder / f"controller-{n}.csv").is_file():
        events = _need(folder / f"controller-{n}-events.csv",
                       "(a run recorded before hil replay existed: record it again)")
        segments.append(Segment(f"controller-{n}", _steps(folder / f"controller-{n}.csv"),
                                read_events(events)))
        n += 1
    return cfg, bus_log, segments


def _bus_log(folder: Path) -> Path:
    """The run's bus log: the one run.json names, in the folder (which may have moved since) or
    where it was written; else ``bus.log``."""
    named = jsondoc.read(folder / "run.json").get("bus_log")
    inside = folder / (Path(named).name if named else buslog.BUS_LOG)
    if inside.is_file() or not named:
        return _need(inside)
    return _need(Path(named))


def _need(path: Path, why: str = "") -> Path:
    if not path.is_file():
        raise InputError(f"{path}: missing" + (f" {why}" if why else ""))
    return path


def _steps(path: Path) -> dict[str, np.ndarray]:
    try:
        rows = tickcsv.read(path)
    except ValueError as err:
        raise InputError(f"{path}: not a controller record ({err})") from None
    missing = [c for c in STEP_COLUMNS if c not in rows]
    if missing:
        raise InputError(f"{path}: missing column(s) {', '.join(missing)}")
    return rows


def full_ticks(ticks: np.ndarray, theta_m: np.ndarray, gauge: np.ndarray,
               sensors: dict[int, tuple[float, float]], name: str) -> np.ndarray:
    """A record's 16-bit ticks as the log's full counts: its first step is the first tick of the
    log with those low bits and the same sensor values, the rest follow in order (a controller
    only steps forward)."""
    if len(ticks) == 0:
        return np.zeros(0, dtype=np.int64)
    k0, first = int(ticks[0]), (float(theta_m[0]), float(gauge[0]))
    start = min((t for t, s in sensors.items() if t % TICK_STAMP_MODULO == k0 and s == first),
                default=None)
    if start is None:
        raise InputError(f"{name}: its first step (tick {k0}) has no sensor frames of the same "
                         f"values in the bus log: not the same run")
    steps = (np.diff(ticks.astype(np.int64)) % TICK_STAMP_MODULO)
    return start + np.concatenate(([0], np.cumsum(steps)))


# -- the replay ---------------------------------------------------------------------------------

def dbc_value(theta_m_ref_rad: float) -> float:
    """A set point [rad] as a DRIVE_CMD carries it (the DBC's ThetaMRef scale); nan for one it
    cannot carry."""
    layout = Layout.of(DRIVE_CMD.frame_id)
    values = {sig.name: 0 for sig in DRIVE_CMD.signals}
    values["ThetaMRef"] = theta_m_ref_rad
    try:
        return layout.decode(bytes(layout.encode(values)))["ThetaMRef"]
    except ValueError:
        return math.nan


@dataclass
class Compared:
    """The set points compared: per command, the tick it answers, its due tick, replayed and
    recorded θm* [rad], and whether it was a held output."""

    segment: list[str] = field(default_factory=list)
    tick: list[int] = field(default_factory=list)
    due: list[int] = field(default_factory=list)
    replayed: list[float] = field(default_factory=list)
    recorded: list[float] = field(default_factory=list)
    held: list[bool] = field(default_factory=list)
    steps: int = 0
    not_on_bus: int = 0
    sensor_mismatches: int = 0
    schedule_mismatches: int = 0
    filled: list[str] = field(default_factory=list)  # configuration keys not in the run's file

    def add(self, segment: str, tick: int, due: int, replayed: float, recorded: float,
            held: bool) -> None:
        for name, v in (("segment", segment), ("tick", tick), ("due", due),
                        ("replayed", replayed), ("recorded", recorded), ("held", held)):
            getattr(self, name).append(v)

    @property
    def delta(self) -> np.ndarray:
        return np.abs(np.array(self.replayed) - np.array(self.recorded))

    def first_beyond(self, tolerance_rad: float) -> int | None:
        """Index of the first set point off by more than the tolerance (None: none)."""
        off = np.nonzero(~(self.delta <= tolerance_rad))[0]
        return int(off[0]) if off.size else None


class SegmentReplay:
    """One controller process replayed: ``run(segment, ticks, bus, index, trip, out)``."""

    def __init__(self, cfg: dict[str, Any]) -> None:
        inline = cfg["estimator"]["fit_runner"] == "inline"
        self.core = ControllerCore.from_config(cfg, inline_fit=inline)
        self.sup = self.core.supervisor
        self.limiter = SetPointLimiter.from_config(cfg, TS_S)
        self.takeover = TakeOver.from_config(cfg, TS_S, self.sup.take_over_reference)
        self._referenced = False
        self._result: Any = None
        self._events: deque[tuple[int, str]] = deque()

    def run(self, seg: Segment, ticks: np.ndarray, bus: BusRecord, index: np.ndarray,
            trip: np.ndarray, out: Compared) -> None:
        s = seg.steps
        self._events = deque(seg.events)
        # a record from before the take-over wrote no REFERENCE when the first step had one
        self._referenced = all(event != REFERENCE for _, event in seg.events)
        holds = holds_before(index)
        last: tuple[int, float, float] | None = None  # tick, θm, Γ̂ of the last step
        # a record from before the take-over: the drive taken as engaged throughout
        engaged = s.get("engaged", np.ones(len(ticks)))
        for i, k in enumerate(ticks.tolist()):
            theta, gauge = self._sensors(bus, k, s, i, out)
            self._between()
            r_operator = float(s["reference_rad"][i]) if self._referenced else None
            r = self.takeover.reference(r_operator, bool(engaged[i]), theta)  # as the node does
            for n, j in enumerate(holds.get(i, ()), start=1):  # held outputs since the last step
                u = self._send(int(last[0]) + n, self.core.hold())
                out.add(seg.name, int(last[0]) + n, int(bus.due[j]), u, float(bus.value[j]), True)
            if last is not None:
                self._gap(k - last[0] - 1, r, last, theta, gauge)
            out.schedule_mismatches += self.sup.tick != int(s["core_tick"][i])
            step = self.core.track if self.takeover.tracking else self.core.step
            u = self._send(k, step(r, theta, gauge))
            last = (k, theta, gauge)
            out.steps += 1
            if index[i] < 0 and u == u and math.isnan(s["theta_m_ref_sent_rad"][i]):
                out.add(seg.name, k, k, u, math.nan, False)  # the recording sent nothing here
            elif index[i] < 0:
                out.not_on_bus += u == u
            else:
                out.add(seg.name, k, k + int(trip[i]), u, float(bus.value[index[i]]), False)

    def _sensors(self, bus: BusRecord, k: int, s: dict[str, np.ndarray], i: int,
                 out: Compared) -> tuple[float, float]:
        """The step's sensors from the log (the record's where the log has none)."""
        recorded = (float(s["theta_m_rad"][i]), float(s["gauge_nm"][i]))
        logged = bus.sensors.get(k)
        out.sensor_mismatches += logged != recorded
        return logged or recorded

    def _between(self) -> None:
        """The recorded events up to this core tick, in their order."""
        while self._events and self._events[0][0] <= self.sup.tick:
            _, event = self._events.popleft()
            if event == TAKEN:
                job = self.sup.take_fit_job() if self.sup.wants_fit else None
                self._result = None if job is None else job()
            elif event == APPLIED and self._result is not None:
                self.sup.apply_fit_result(self._result)
                self._result = None
            elif event == FAILED:
                self.sup.inline_fit, self._result = True, None
            elif event == REFERENCE:
                self._referenced = True

    def _gap(self, gap: int, r: float, last: tuple[int, float, float], theta: float,
             gauge: float) -> None:
        """Ticks that never came before this step, filled or coasted as controller.node does."""
        if 0 < gap <= MAX_FILL_TICKS:
            _, theta_0, gauge_0 = last
            for n in range(1, gap + 1):
                w = n / (gap + 1)
                self.core.fill(r, theta_0 + w * (theta - theta_0), gauge_0 + w * (gauge - gauge_0))
        elif 0 < gap <= MAX_COAST_TICKS:
            self.core.coast(gap)

    def _send(self, stamp: int, u: float) -> float:
        return u if u != u else dbc_value(self.limiter.limit(stamp, u))


def run_config(path: Path, overrides: list[str] = ()) -> tuple[dict[str, Any], list[str]]:
    """The run's configuration (its config.toml) with ``overrides``; keys the current build has
    and the run's file has not (added since) take their bundled defaults, listed second. The
    replayed controller is the builtin one: another ``controller.kind`` is an InputError."""
    try:
        data = tomllib.loads(path.read_text())
        base = tomllib.loads(defaults.CONFIG.read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as err:
        raise InputError(f"{path}: not a readable configuration ({err})") from None
    filled = _fill(data, base)
    given = [config.apply_override(data, item) for item in overrides]
    config.validate(data, str(path), frozenset(given))
    kind = data["controller"]["kind"]
    if kind != "builtin":
        raise InputError(f"{path}: controller.kind = \"{kind}\": hil replay reruns the "
                         f"builtin controller only")
    return data, filled


def _fill(data: dict[str, Any], base: dict[str, Any], prefix: str = "") -> list[str]:
    filled = []
    for key, value in base.items():
        if isinstance(value, dict) and isinstance(data.setdefault(key, {}), dict):
            filled += _fill(data[key], value, f"{prefix}{key}.")
        elif key not in data:
            data[key] = value
            filled.append(prefix + key)
    return filled


def replay(folder: Path, overrides: list[str] = ()) -> Compared:
    """Replay every controller segment of the HIL run ``folder`` with the configuration it ran
    with plus ``overrides`` (``KEY=VALUE``)."""
    cfg_path, bus_log, segments = run_files(folder)
    cfg, out_filled = run_config(cfg_path, overrides)
    bus = read_bus(bus_log)
    matcher = CommandMatcher(bus.due, bus.value)
    out, after = Compared(filled=out_filled), -1
    for seg in segments:
        s = seg.steps
        ticks = full_ticks(s["tick"], s["theta_m_rad"], s["gauge_nm"], bus.sensors,
                           str(folder / f"{seg.name}.csv"))
        sent = np.array([dbc_value(u) for u in s["theta_m_ref_sent_rad"].tolist()])
        index, trip = matcher.match(ticks, sent, after)
        SegmentReplay(cfg).run(seg, ticks, bus, index, trip, out)
        after = max(after, int(index.max(initial=-1)))
    if not out.tick:
        raise InputError(f"{bus_log}: none of the controller's set points is in it: not the "
                         f"log of this run")
    return out
