"""``ZenohBus``: a python-can bus whose frames travel over the Zenoh link to the rig (DESIGN §4).

``can.Bus(interface="zenoh", channel="hil/<rig>", endpoint="tcp/host:7447")``. The console side
(default) publishes what it sends on ``hil/<rig>/can/down`` and receives ``hil/<rig>/can/up``:
the rig's bus as the gateway carries it, delays included. ``side="rig"`` swaps the two and listens
on the endpoint itself, standing in for a gateway (benchmarks, tests).

The endpoint comes from the ``endpoint`` (or ``endpoints``) argument, else ``$HIL_LINK_ENDPOINT``,
else ``link.endpoint`` of hil.toml (the ``config`` argument, ``$HIL_CONFIG`` or ``./hil.toml``);
the channel defaults to ``hil/<rig.name>``. So ``python -m can.logger -i zenoh -c hil/bench1``
works as is, and ``--bus-kwargs endpoint=tcp/host:7447`` (last on the command line) or
``HIL_LINK_ENDPOINT=tcp/host:7447`` points it, ``cantools monitor`` or ``can.viewer`` elsewhere.

Received frames are stamped with their arrival time (``time.time()``, [s]) or, with
``timestamps="source"``, with the time the rig's gateway heard them on the rig bus.
"""

from __future__ import annotations

import os
import queue
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import can

from protocol.endpoints import ENDPOINT_ENV, split_endpoints
from protocol.errors import ConfigError, LinkError
from protocol.link import LinkKeys, SequenceTracker, decode_batch, encode_batch
from protocol.security import LinkSecurity
from protocol.sessions import direct_callback, session_config

CONFIG_ENV = "HIL_CONFIG"
SIDES = ("console", "rig")
TIMESTAMPS = ("arrival", "source")
MATCH_WAIT_S = 2.0


def _hil_config(config: str | os.PathLike[str] | None) -> dict[str, Any] | None:
    from rig import config as rig_config

    path = Path(config or os.environ.get(CONFIG_ENV) or rig_config.DEFAULT_PATH)
    if config is None and not path.exists():
        return None
    return rig_config.load(path)


class ZenohBus(can.BusABC):
    """The rig's CAN bus over Zenoh; python-can's filtering, iteration and notifiers work on it."""

    def __init__(self, channel: str | None = None, endpoint: str | list[str] | None = None,
                 side: str = "console", config: str | None = None,
                 connect_timeout_s: float | None = None, timestamps: str = "arrival",
                 receive_own_messages: bool = False, alive: str | None = None,
                 security: LinkSecurity | None = None, role: str = "controller",
                 can_filters: can.typechecking.CanFilters | None = None, **kwargs: Any) -> None:
        """Open a Zenoh session to the rig.

        :param channel: ``hil/<rig>`` (default from hil.toml ``rig.name``).
        :param endpoint: Zenoh locator(s) of the rig's gateway, e.g. ``tcp/10.0.0.2:7447``
            (also accepted as ``endpoints``; a comma-separated string or a list).
        :param side: ``console`` (connects; sends on can/down) or ``rig`` (listens; sends on
            can/up).
        :param config: hil.toml to read the endpoint and rig name from.
        :param connect_timeout_s: how long to wait for the gateway [s] (default hil.toml
            ``link.connect_timeout_s``, else 5 s).
        :param timestamps: ``arrival`` or ``source`` (see the module docstring).
        :param receive_own_messages: also receive the frames this bus sends.
        :param alive: declare the liveliness token ``hil/<rig>/alive/<alive>``.
        :param security: TLS and credentials of the link (default from hil.toml
            ``[link.security]`` when a hil.toml is read, else off).
        :param role: whose identity the hil.toml's security connects as (``controller``: may
            put frames; ``monitor``: read only; protocol.security.ROLES).
        """
        if side not in SIDES:
            raise ValueError(f"side = {side!r}: must be one of {', '.join(SIDES)}")
        if timestamps not in TIMESTAMPS:
            raise ValueError(f"timestamps = {timestamps!r}: must be one of {', '.join(TIMESTAMPS)}")
        endpoint = endpoint or kwargs.pop("endpoints", None) or os.environ.get(ENDPOINT_ENV)
        cfg = None
        if endpoint is None or channel is None or connect_timeout_s is None:
            try:
                cfg = _hil_config(config)
            except ConfigError as err:
                raise can.CanInitializationError(f"zenoh: {err}") from None
        if endpoint is None and cfg is None:
            raise can.CanInitializationError(
                f"zenoh: no endpoint (pass endpoint=..., set ${ENDPOINT_ENV} or use a hil.toml)")
        try:
            self.endpoints = split_endpoints(endpoint or cfg["link"]["endpoint"])  # type: ignore
        except ValueError as err:
            raise can.CanInitializationError(f"zenoh: {err}") from None
        try:
            if security is None and cfg is not None:
                security = LinkSecurity.from_config(cfg, self.endpoints, role)
            if security is not None:
                self.endpoints = security.endpoints(self.endpoints)
        except ConfigError as err:
            raise can.CanInitializationError(f"zenoh: {err}") from None
        self.security = security
        if channel is None:
            if cfg is None:
                raise can.CanInitializationError("zenoh: no channel (pass channel='hil/<rig>')")
            channel = f"hil/{cfg['rig']['name']}"
        if connect_timeout_s is None:
            connect_timeout_s = cfg["link"]["connect_timeout_s"] if cfg else 5.0
        try:
            self.keys = LinkKeys.from_channel(str(channel))
        except ValueError as err:
            raise can.CanInitializationError(f"zenoh: {err}") from None
        self.side, self.timestamps = side, timestamps
        self.channel_info = f"Zenoh {self.keys.channel} via {','.join(self.endpoints)} ({side})"
        self._receive_own = receive_own_messages
        self._rx: queue.SimpleQueue[can.Message | None] = queue.SimpleQueue()
        self._tracker: SequenceTracker[list[can.Message]] = SequenceTracker()
        self._rx_lock, self._tx_lock = threading.Lock(), threading.Lock()
        self._seq = 0
        self.samples_received = self.frames_received = self.frames_sent = self.bad_samples = 0
        self._session = self._open(connect_timeout_s)
        try:
            self._declare(alive)
        except Exception:
            self._session.close()
            raise
        if side == "console":
            self._await_match(min(connect_timeout_s, MATCH_WAIT_S))
        super().__init__(channel=channel, can_filters=can_filters, **kwargs)

    def _declare(self, alive: str | None) -> None:
        import zenoh

        out_key, in_key = ((self.keys.can_down, self.keys.can_up) if self.side == "console"
                           else (self.keys.can_up, self.keys.can_down))
        self._publisher = self._session.declare_publisher(
            out_key, express=True, congestion_control=zenoh.CongestionControl.BLOCK,
            priority=zenoh.Priority.REAL_TIME)
        self._subscriber = self._session.declare_subscriber(in_key,
                                                            direct_callback(self._on_sample))
        self._token = (self._session.liveliness().declare_token(self.keys.alive(alive))
                       if alive else None)

    def _await_match(self, timeout_s: float) -> bool:
        """Wait until the other end subscribes to what we send, so first frames are not lost."""
        end = time.monotonic() + timeout_s
        while not self._publisher.matching_status.matching:
            if time.monotonic() >= end:
                return False
            time.sleep(0.001)
        return True

    def _open(self, connect_timeout_s: float) -> Any:
        import zenoh

        listen = self.side == "rig"
        try:
            return zenoh.open(session_config(self.endpoints, listen, connect_timeout_s,
                                             security=self.security))
        except ConfigError as err:
            raise can.CanInitializationError(f"zenoh: {err}") from None
        except zenoh.ZError as err:
            what = "cannot listen on" if listen else "no rig gateway reachable at"
            within = "" if listen else f" within {connect_timeout_s:g} s"
            raise can.CanInitializationError(
                f"zenoh: {what} {','.join(self.endpoints)}{within} "
                f"({str(err).split(' at /')[0]})") from None

    # -- python-can contract ----------------------------------------------------------------------

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Publish ``msg`` as one sample right away (``timeout`` is not used: the publisher
        blocks only while Zenoh's queue is full)."""
        self.send_batch([msg])

    def send_batch(self, msgs: Sequence[can.Message]) -> None:
        """Publish ``msgs`` as one sample, in order (one put for a node's backlog of steps)."""
        if self._is_shutdown:
            raise can.CanOperationError("zenoh: bus is shut down")
        t_src = time.time()
        with self._tx_lock:
            payload = encode_batch(self._seq, list(msgs), t_src)
            self._seq += 1
            self._publisher.put(payload)
            self.frames_sent += len(msgs)
        if self._receive_own:
            for msg in msgs:
                self._rx.put(can.Message(
                    timestamp=t_src, arbitration_id=msg.arbitration_id, data=msg.data,
                    dlc=msg.dlc, is_extended_id=msg.is_extended_id,
                    is_remote_frame=msg.is_remote_frame, is_rx=False, channel=self.keys.channel,
                    check=False))

    @property
    def queued(self) -> int:
        """Frames received and not yet read."""
        return self._rx.qsize()

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        try:
            if timeout is None:
                msg = self._rx.get()
            elif timeout <= 0:
                msg = self._rx.get_nowait()
            else:
                msg = self._rx.get(timeout=timeout)
        except queue.Empty:
            self._release(self._expire_held())
            return None, False
        return msg, False

    def shutdown(self) -> None:
        """Undeclare everything and close the Zenoh session."""
        if self._is_shutdown:
            return
        super().shutdown()
        for entity in (self._token, self._subscriber, self._publisher):
            if entity is not None:
                entity.undeclare()
        self._session.close()
        self._rx.put(None)

    @property
    def link_stats(self) -> dict[str, Any]:
        """Samples and frames moved so far and the sequence check of the incoming samples."""
        return {"samples_received": self.samples_received, "frames_received": self.frames_received,
                "frames_sent": self.frames_sent, "bad_samples": self.bad_samples,
                "sequence": self._tracker.stats.as_dict()}

    # -- incoming samples -----------------------------------------------------------------------

    def _on_sample(self, sample: Any) -> None:
        now = time.time()
        try:
            batch = decode_batch(sample.payload.to_bytes())
        except ValueError:
            self.bad_samples += 1
            return
        with self._rx_lock:
            self.samples_received += 1
            released = self._tracker.push(batch.seq, batch.frames, now)
            released += self._tracker.expire(now)
        self._release(released, now)

    def _expire_held(self) -> list[list[can.Message]]:
        if not self._tracker.holding:
            return []
        with self._rx_lock:
            return self._tracker.expire(time.time())

    def _release(self, batches: list[list[can.Message]], now: float | None = None) -> None:
        for frames in batches:
            for msg in frames:
                if self.timestamps == "arrival":
                    msg.timestamp = now if now is not None else time.time()
                msg.channel = self.keys.channel
                self._rx.put(msg)
                self.frames_received += 1


def open_link_bus(cfg: dict[str, Any]) -> ZenohBus:
    """The rig's bus over the link for a validated hil.toml (endpoint, rig name, connect timeout,
    security); raises LinkError when the gateway cannot be reached."""
    try:
        return ZenohBus(channel=f"hil/{cfg['rig']['name']}", endpoint=cfg["link"]["endpoint"],
                        connect_timeout_s=cfg["link"]["connect_timeout_s"],
                        security=LinkSecurity.from_config(cfg, role="controller"))
    except can.CanInitializationError as err:
        raise LinkError(str(err)) from None
