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
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any, BinaryIO

from protocol.errors import LinkError
from protocol.link import LinkKeys

RECORDS = "records"
TICK_COLUMN = "tick"
TRUTH = "truth.csv"


def records_key(keys: LinkKeys, name: str = "**") -> str:
    """``hil/<rig>/records/<name>``."""
    return f"{keys.channel}/{RECORDS}/{name}"


def tick_of(line: bytes) -> float | None:
    """The tick of a tick-CSV row (None: the header, or a row being written)."""
    head = line.partition(b",")[0]
    return float(head) if line.endswith(b"\n") and head.lstrip(b"-").isdigit() else None


def stamp_of(line: bytes) -> float | None:
    """The timestamp of a candump log line ``(timestamp) channel id#data``."""
    if not (line.startswith(b"(") and line.endswith(b"\n")):
        return None
    try:
        return float(line[1:line.find(b")")])
    except ValueError:
        return None


def _first_at(fh: BinaryIO, size: int, key: Callable[[bytes], float | None],
              target: float) -> int:
    """The offset of the first line whose key is >= ``target``, by bisection over the file's
    bytes (its lines are in key order), so a long-running rig's records are not read whole."""
    def line_start(offset: int) -> int:
        if offset == 0:
            return 0
        fh.seek(offset - 1)
        fh.readline()
        return fh.tell()

    def at_or_after(offset: int) -> bool:
        fh.seek(line_start(offset))
        for line in iter(fh.readline, b""):
            value = key(line)
            if value is not None:
                return value >= target
        return True

    low, high = 0, size
    while low < high:
        mid = (low + high) // 2
        if at_or_after(mid):
            high = mid
        else:
            low = mid + 1
    return line_start(low)


def read_window(path: Path, key: Callable[[bytes], float | None], low: float | None,
                high: float | None, header: bool = False) -> bytes:
    """The lines of ``path`` whose key is within [low, high] (either None: open), after its
    first line with ``header``."""
    with path.open("rb") as fh:
        first = fh.readline()
        out = [first] if header else []
        size = fh.seek(0, 2)
        fh.seek(0 if low is None else _first_at(fh, size, key, low))
        for line in iter(fh.readline, b""):
            value = key(line)
            if value is None:
                continue
            if high is not None and value > high:
                break
            if low is None or value >= low:
                out.append(line)
    return b"".join(out)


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
        if path.suffix == ".log" and (self.folder / TRUTH).is_file():
            return read_window(path, stamp_of, *self._walls(from_tick, to_tick))
        with path.open("rb") as fh:
            tick_csv = fh.readline().startswith(TICK_COLUMN.encode() + b",")
        if tick_csv:
            return read_window(path, tick_of, from_tick, to_tick, header=True)
        return path.read_bytes()

    def _walls(self, from_tick: int | None, to_tick: int | None
               ) -> tuple[float | None, float | None]:
        """The wall times [s] of the window's first and last tick in the ground truth (None:
        open)."""
        text = read_window(self.folder / TRUTH, tick_of, from_tick, to_tick, header=True).decode()
        found = list(csv.DictReader(io.StringIO(text)))
        if not found or "wall_s" not in found[0]:  # no tick of the window (yet): no frame
            return (None, None) if from_tick is None and to_tick is None else (math.inf,
                                                                                 math.inf)
        return (None if from_tick is None else float(found[0]["wall_s"]),
                None if to_tick is None else float(found[-1]["wall_s"]))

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
