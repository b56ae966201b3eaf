"""Live summaries of the rig's processes over Zenoh (``hil rig``, DESIGN §6): the emulator and the
gateway each answer ``hil/<rig>/records/live/<name>.json`` with their summary so far.

A query without a payload gets the summary so far: counters, timing, the rig tick it was taken
at (``tick``) and ``marks``, how many samples each timing figure had then. A query whose payload
is such an earlier reply gets the summary of what came after it: its counters minus the earlier
ones, its timing over the samples since. A console host takes one at the start of a remote run
and one at its end, and so has the run's own figures in the shape of the ``--summary`` file a
one-host run's process writes (rig.runs.evaluate reads either).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from typing import Any

from protocol.errors import LinkError
from protocol.link import LinkKeys

LIVE = "live"


def live_key(keys: LinkKeys, name: str) -> str:
    """``hil/<rig>/records/live/<name>.json``."""
    return f"{keys.channel}/records/{LIVE}/{name}.json"


def minus(now: Any, base: Any) -> Any:
    """``now`` less ``base``, number by number (dicts key by key; what ``base`` lacks stays)."""
    if isinstance(now, dict) and isinstance(base, dict):
        return {k: minus(v, base[k]) if k in base else v for k, v in now.items()}
    if isinstance(now, int | float) and isinstance(base, int | float) and \
            not isinstance(now, bool):
        return now - base
    return now


def since(now: dict[str, Any], base: dict[str, Any] | None, counters: tuple[str, ...]
          ) -> dict[str, Any]:
    """``now`` with each entry named in ``counters`` less ``base``'s (all of ``now`` without a
    base)."""
    if base is None:
        return now
    return {k: minus(v, base.get(k)) if k in counters else v for k, v in now.items()}


def mark_of(base: dict[str, Any] | None, name: str) -> int:
    """How many samples of timing figure ``name`` an earlier reply had (0 without one)."""
    return int((base or {}).get("marks", {}).get(name, 0))


class LiveSummary:
    """Answers ``live_key(keys, name)`` on ``session`` with ``summary(base)`` as JSON."""

    def __init__(self, session: Any, keys: LinkKeys, name: str,
                 summary: Callable[[dict[str, Any] | None], dict[str, Any]]) -> None:
        self.key, self.summary = live_key(keys, name), summary
        self._queryable = session.declare_queryable(self.key, self._on_query)

    def undeclare(self) -> None:
        self._queryable.undeclare()

    def _on_query(self, query: Any) -> None:
        try:
            raw = b"" if query.payload is None else bytes(query.payload.to_bytes())
            base = json.loads(raw) if raw else None
            if base is not None and not isinstance(base, dict):
                raise ValueError("the payload must be an earlier reply (a JSON object)")
            query.reply(self.key, json.dumps(self.summary(base)).encode())
        except (ValueError, TypeError, KeyError) as err:
            query.reply_err(f"{self.key}: {err}".encode())


def fetch_live(session: Any, keys: LinkKeys, name: str, base: dict[str, Any] | None = None,
               timeout_s: float = 5.0) -> dict[str, Any]:
    """The live summary of rig process ``name`` (since ``base``, an earlier reply); with
    ``sent_s`` / ``received_s`` (this host's wall clock) added, for mapping this host's time to
    the rig's ticks. Raises LinkError when nobody answers or the answer is an error."""
    key = live_key(keys, name)
    payload = None if base is None else json.dumps(base).encode()
    sent = time.time()
    for reply in session.get(key, payload=payload, timeout=timeout_s):
        if reply.ok is None:
            raise LinkError(bytes(reply.err.payload.to_bytes()).decode(errors="replace"))
        body = json.loads(bytes(reply.ok.payload.to_bytes()))
        return {**body, "sent_s": sent, "received_s": time.time()}
    raise LinkError(f"the rig's {name} did not answer {key} within {timeout_s:g} s")


def tick_at_wall(reply: dict[str, Any], wall_s: float, ts_s: float) -> float:
    """The rig tick at this host's wall time ``wall_s`` [s], from a fetched emulator summary:
    its tick was being served (half a period in, on average) midway between the query's sending
    and the reply's arrival, so the error is at most half the round trip and no clock is
    compared across hosts."""
    midway = (reply["sent_s"] + reply["received_s"]) / 2
    return float(reply["tick"]) + 0.5 + (wall_s - midway) / ts_s
