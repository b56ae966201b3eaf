"""The emulator's Zenoh fault listener (``hil emulator --zenoh``, DESIGN §4).

Plant and sensor faults published on ``hil/<rig>/fault/<kind>`` become ``emulator.faults.Fault``
and go to ``EmulatorNode.inject``; once the node applied one (at a tick), it is acknowledged on
``fault/ack`` with the rig time [s] and the wall time [s] it took effect. Kinds: payload [kg],
gauge-offset [N·m], gauge-drift [N·m/s], gauge-noise [N·m std], and corrupt [frame count] of the
frames the emulated devices send (link faults belong to the gateway).

The Zenoh session, a client of the gateway, is opened by a thread of its own at normal
scheduling: the rig clock neither waits for the gateway nor shares its real-time priority with
Zenoh's threads, and acks are published from that thread, off the tick path.
"""

from __future__ import annotations

import os
import queue
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any

from emulator.faults import Fault
from emulator.node import EmulatorNode
from protocol.errors import HilError
from protocol.faults import EMULATOR, owner
from protocol.link import RESET, FaultAck, FaultCommand, LinkKeys
from protocol.live import LiveSummary
from protocol.security import LinkSecurity
from protocol.sessions import direct_callback, open_session

CLOSE_WAIT_S = 3.0


class FaultListener:
    """Feeds faults from Zenoh into ``node`` and acknowledges them."""

    def __init__(self, node: EmulatorNode, rig: str, endpoints: list[str],
                 log: Callable[[str], None] = print, security: LinkSecurity | None = None) -> None:
        self.node, self.keys, self.endpoints, self.log = node, LinkKeys(rig), endpoints, log
        self.security = security
        self._pending: deque[tuple[Fault, str]] = deque()
        self._lock = threading.Lock()
        self._acks: queue.SimpleQueue[FaultAck | None] = queue.SimpleQueue()
        self._session: Any = None
        self._closed = False
        self._chained = node.on_fault
        node.on_fault = self._applied
        node.on_reset = self._was_reset
        self._resets: deque[str] = deque()
        self._thread = threading.Thread(target=self._serve, name="fault-listener", daemon=True)

    def start(self) -> FaultListener:
        self._thread.start()
        return self

    def close(self) -> bool:
        """Stop acknowledging, undeclare and close the session; False when the listener thread
        is still inside Zenoh after CLOSE_WAIT_S (e.g. its gateway went first, on a loaded
        host): the process must then leave without finalizing the interpreter (rig.cli.emulator),
        which would end that thread inside Zenoh's native code and abort the process."""
        self._closed = True
        self._acks.put(None)
        self._thread.join(CLOSE_WAIT_S)
        return not self._thread.is_alive()

    # -- listener thread --------------------------------------------------------------------------

    def _serve(self) -> None:
        if hasattr(os, "sched_setscheduler"):
            try:
                os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
            except OSError:
                pass
        try:
            session = open_session(self.endpoints, security=self.security,
                                   connect_timeout_s=None, who="emulator fault listener")
        except HilError as err:  # the link, or a [link.security] file
            self.log(f"emulator: no Zenoh fault listener: {err}")
            return
        publisher = session.declare_publisher(self.keys.fault_ack)
        entities = [publisher, session.declare_subscriber(self.keys.fault(),
                                               direct_callback(self._on_command)),
                    session.declare_subscriber(self.keys.reset,
                                               direct_callback(self._on_reset)),
                    session.liveliness().declare_token(self.keys.alive("emulator")),
                    LiveSummary(session, self.keys, "emulator", self.node.snapshot)]
        try:
            while not self._closed:
                ack = self._acks.get()
                if ack is not None:
                    publisher.put(ack.encode())
                    self.log(f"emulator: fault {ack.kind} {ack.value:g} "
                             + (f"rejected: {ack.error}" if ack.error
                                else f"applied at rig time {ack.rig_t_s:.3f} s"))
        finally:
            for entity in reversed(entities):
                entity.undeclare()
            session.close()

    def _on_command(self, sample: Any) -> None:
        kind = self.keys.kind_of(str(sample.key_expr))
        if kind is None:
            return
        try:
            cmd = FaultCommand.decode(kind, sample.payload.to_bytes())
            if owner(kind, cmd.frame_id) != EMULATOR:
                return
        except (ValueError, KeyError):
            return  # unknown kind, malformed or unknown frame id: the gateway answers those
        fault = Fault(cmd.kind, cmd.value, cmd.frame_id)
        problem = fault.problem()
        if problem:
            self._acks.put(FaultAck(cmd.request_id, kind, cmd.value, cmd.frame_id, EMULATOR,
                                    time.time(), error=problem))
            return
        with self._lock:
            self._pending.append((fault, cmd.request_id))
        self.node.inject(fault)

    def _on_reset(self, sample: Any) -> None:
        """A reset request (protocol.link.LinkKeys.reset): done at the next tick, then acked."""
        try:
            cmd = FaultCommand.decode(RESET, sample.payload.to_bytes())
        except ValueError:
            return
        with self._lock:
            self._resets.append(cmd.request_id)
        self.node.request_reset()

    # -- emulator tick thread -------------------------------------------------------------------

    def _was_reset(self, rig_t_s: float) -> None:
        t_effective = time.time()
        with self._lock:
            requests, self._resets = list(self._resets), deque()
        for request_id in requests:
            self._acks.put(FaultAck(request_id, RESET, 0.0, None, EMULATOR, t_effective,
                                    rig_t_s=round(rig_t_s, 6)))

    def _applied(self, fault: Fault, rig_t_s: float) -> None:
        t_effective = time.time()
        with self._lock:
            request = self._pending.popleft() if self._pending and \
                self._pending[0][0] is fault else None
        if request is not None:
            self._acks.put(FaultAck(request[1], fault.kind, fault.value, fault.frame_id,
                                    EMULATOR, t_effective, rig_t_s=round(rig_t_s, 6)))
        if self._chained:
            self._chained(fault, rig_t_s)
