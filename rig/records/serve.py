"""The rig's records over Zenoh (DESIGN §2, ``hil rig``): a queryable under
``hil/<rig>/records/**`` answers a rig-time window of the records in a folder, so a console
host can evaluate a run on rig time (the SYNC tick) without clocks synchronised between hosts.

A query ``hil/<rig>/records/<file>?from_tick=A;to_tick=B`` (both optional, ticks inclusive)
gets one reply: a tick CSV (first column ``tick``, rig.records.tickcsv) as its header and the
rows of the window; a candump bus log (``.log``) the frames stamped within the window's wall
times, which the ground truth (``truth.csv``, the same host's clock) gives; any other file
whole. A file that is not there, or a name that leaves the folder, gets an error reply naming
it. :func:`fetch` is the client side. The processes' live summaries (protocol.live) are one
level deeper, ``records/live/<name>.json``, and answered by the processes themselves.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Any

from protocol.errors import LinkError
from protocol.link import LinkKeys

RECORDS = "records"
TICK_COLUMN = "tick"
TRUTH = "truth.csv"


def records_key(keys: LinkKeys, name: str = "**") -> str:
    """``hil/<rig>/records/<name>``."""
    return f"{keys.channel}/{RECORDS}/{name}"


def window(text: str, from_tick: int | None, to_tick: int | None) -> str:
    """The header and the rows of a tick CSV with from_tick <= tick <= to_tick."""
    lines = text.splitlines(keepends=True)
    if not lines or not lines[0].startswith(TICK_COLUMN + ","):
        return text
    low = -1 if from_tick is None else from_tick
    high = None if to_tick is None else to_tick
    out = [lines[0]]
    for line in lines[1:]:
        head = line.partition(",")[0]
        if not line.endswith("\n") or not head.strip().lstrip("-").isdigit():
            continue  # a row being written when the file was read
        tick = int(head)
        if tick >= low and (high is None or tick <= high):
            out.append(line)
    return "".join(out)


def wall_window(text: str, low: float, high: float) -> str:
    """The lines of a candump log (``(timestamp) channel id#data``) stamped within [low, high]."""
    out = []
    for line in text.splitlines(keepends=True):
        stamp = line[1:line.find(")")] if line.startswith("(") else ""
        try:
            if low <= float(stamp) <= high:
                out.append(line)
        except ValueError:
            continue
    return "".join(out)


class RecordServer:
    """Serves the files of ``folder`` under ``hil/<rig>/records/**`` on ``session``."""

    def __init__(self, session: Any, keys: LinkKeys, folder: Path) -> None:
        self.session, self.keys, self.folder = session, keys, folder.resolve()
        self.queries = 0
        self._queryable: Any = None

    def start(self) -> RecordServer:
        self._queryable = self.session.declare_queryable(records_key(self.keys, "*"),
                                                         self._on_query)
        return self

    def close(self) -> None:
        if self._queryable is not None:
            self._queryable.undeclare()
            self._queryable = None

    def answer(self, name: str, from_tick: int | None, to_tick: int | None) -> bytes:
        """The reply for file ``name`` over the window; raises LinkError for a bad name."""
        path = (self.folder / name).resolve()
        if self.folder not in path.parents or not path.is_file():
            raise LinkError(f"records: no file {name!r} in the rig's records")
        text = path.read_text()
        if path.suffix == ".log" and (self.folder / TRUTH).is_file():
            return wall_window(text, *self._walls(from_tick, to_tick)).encode()
        return window(text, from_tick, to_tick).encode()

    def _walls(self, from_tick: int | None, to_tick: int | None) -> tuple[float, float]:
        """The wall times [s] of the window's first and last tick in the ground truth."""
        low, high = -float("inf"), float("inf")
        with (self.folder / TRUTH).open() as fh:
            rows = csv.reader(fh)
            header = next(rows, [])
            wall = header.index("wall_s") if "wall_s" in header else None
            if wall is None:
                return low, high
            first = last = None
            for row in rows:
                if len(row) != len(header):
                    continue
                tick = int(row[0])
                if from_tick is None or tick >= from_tick:
                    if to_tick is not None and tick > to_tick:
                        break
                    first = float(row[wall]) if first is None else first
                    last = float(row[wall])
        return (low if from_tick is None or first is None else first,
                high if to_tick is None or last is None else last)

    def _on_query(self, query: Any) -> None:
        self.queries += 1
        key = str(query.key_expr)
        name = key[len(records_key(self.keys, "")):]
        try:
            low, high = (_tick(query.parameters, k) for k in ("from_tick", "to_tick"))
            query.reply(key, self.answer(name, low, high))
        except (LinkError, ValueError, OSError) as err:
            query.reply_err(str(err).encode())


def _tick(parameters: Any, name: str) -> int | None:
    value = parameters.get(name)
    if value in (None, ""):
        return None
    try:
        return int(value)
    except ValueError:
        raise ValueError(f"records: {name} = {value!r}: must be an integer tick") from None


def fetch(session: Any, keys: LinkKeys, name: str, from_tick: int | None = None,
          to_tick: int | None = None, timeout_s: float = 10.0) -> bytes:
    """The rig's file ``name`` over the tick window; raises LinkError when no rig answers or it
    answers with an error."""
    params = [f"{k}={v}" for k, v in (("from_tick", from_tick), ("to_tick", to_tick))
              if v is not None]
    selector = records_key(keys, name) + ("?" + ";".join(params) if params else "")
    for reply in session.get(selector, timeout=timeout_s):
        if reply.ok is not None:
            return bytes(reply.ok.payload.to_bytes())
        raise LinkError(bytes(reply.err.payload.to_bytes()).decode(errors="replace"))
    raise LinkError(f"records: no rig answered {selector} within {timeout_s:g} s")


def rows(data: bytes) -> list[dict[str, str]]:
    """A fetched tick CSV as dict rows."""
    return list(csv.DictReader(io.StringIO(data.decode())))
