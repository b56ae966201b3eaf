"""Zenoh sessions of the operator link (DESIGN §4): configuration, opening, liveliness.

Topology: the gateway is the rig end of the link, a Zenoh peer listening on ``link.endpoint``;
every other process (console-side buses, ``hil fault``, the emulator's fault listener, the
console) is a Zenoh client of it, so the gateway routes between them.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from protocol.endpoints import split_endpoints
from protocol.errors import LinkError
from protocol.security import LinkSecurity
from protocol.tls_probe import diagnose

if TYPE_CHECKING:
    import zenoh


def session_config(endpoints: list[str], listen: bool,
                   connect_timeout_s: float | None = 5.0,
                   security: LinkSecurity | None = None) -> zenoh.Config:
    """A Zenoh config: ``listen`` -> a peer listening on ``endpoints`` (the gateway); otherwise
    a client connecting to them, waiting up to ``connect_timeout_s`` [s] (None: for ever).
    ``security`` (protocol.security, from ``[link.security]``) switches ``tcp/`` endpoints to
    ``tls/`` and adds TLS, authentication and, on the gateway, the access-control list; it
    raises SecurityError when a file it needs is missing."""
    import zenoh

    if security is not None:
        endpoints = security.endpoints(endpoints)
    cfg = zenoh.Config()
    if security is not None:
        security.apply(cfg, listen)
    cfg.insert_json5("scouting/multicast/enabled", "false")
    cfg.insert_json5("scouting/gossip/enabled", "false")
    if listen:
        cfg.insert_json5("mode", '"peer"')
        cfg.insert_json5("listen/endpoints", json.dumps(endpoints))
    else:
        timeout_ms = -1 if connect_timeout_s is None else max(1, round(connect_timeout_s * 1000))
        cfg.insert_json5("mode", '"client"')
        cfg.insert_json5("connect/endpoints", json.dumps(endpoints))
        cfg.insert_json5("connect/timeout_ms", json.dumps({"client": timeout_ms}))
        cfg.insert_json5("connect/exit_on_failure", json.dumps({"client": True}))
        cfg.insert_json5("connect/retry", json.dumps(
            {"period_init_ms": 100, "period_max_ms": 1000, "period_increase_factor": 2}))
    return cfg


def direct_callback(fn: Callable[[Any], None]) -> Any:
    """A Zenoh handler running ``fn`` on Zenoh's receiving thread rather than on a Python
    thread of its own: one hand-over less per sample, and no non-daemon thread that keeps the
    interpreter from exiting when a session is left open."""
    import zenoh

    try:
        return zenoh.handlers.Callback(fn, indirect=False)
    except TypeError:  # a zenoh without the (unstable) option
        return fn


def reason(err: Exception) -> str:
    """A Zenoh error's message without its Rust source location."""
    return str(err).split(" at /")[0]


def open_session(endpoints: list[str], listen: bool = False,
                 security: LinkSecurity | None = None, connect_timeout_s: float | None = 5.0,
                 who: str = "hil") -> zenoh.Session:
    """A Zenoh session configured by :func:`session_config`; raises LinkError naming ``who``
    when the gateway is not reachable (a client) or the endpoints cannot be listened on."""
    import zenoh

    config = session_config(endpoints, listen, connect_timeout_s, security)
    try:
        return zenoh.open(config)
    except zenoh.ZError as err:
        where = ",".join(endpoints)
        if listen:
            raise LinkError(f"{who}: cannot listen on {where}: {reason(err)}") from None
        why = _tls_failure(endpoints, security)
        if why is not None:
            raise LinkError(f"{who}: cannot connect to the rig gateway at {why}") from None
        within = "" if connect_timeout_s is None else f" within {connect_timeout_s:g} s"
        raise LinkError(f"{who}: no rig gateway reachable at {where}{within} "
                        f"({reason(err)})") from None


def _tls_failure(endpoints: list[str], security: LinkSecurity | None) -> str | None:
    """"ENDPOINT: why" for the first TLS endpoint whose handshake fails (protocol.tls_probe)."""
    if security is None or not security.on:
        return None
    for endpoint in security.endpoints(endpoints):
        why = diagnose(endpoint, security)
        if why is not None:
            return f"{endpoint}: {why}"
    if security.mode == "tls-password":
        return (f"{','.join(endpoints)}: the TLS handshake passes: most likely the gateway "
                f"refused the user name or password (link.security.user = {security.user!r})")
    return None


def client_session(cfg: dict[str, Any], who: str, connect_timeout_s: float | None = 5.0,
                   role: str = "console") -> zenoh.Session:
    """A client session to the gateway of a validated hil.toml (``link.endpoint``,
    ``[link.security]``) as the identity of ``role`` (protocol.security.ROLES)."""
    return open_session(split_endpoints(cfg["link"]["endpoint"]), False,
                        LinkSecurity.from_config(cfg, role=role), connect_timeout_s, who)


def wait_alive(session: Any, key: str, timeout_s: float) -> bool:
    """Poll the liveliness token ``key`` until it is there or ``timeout_s`` [s] passed."""
    end = time.monotonic() + timeout_s
    while True:
        if any(reply.ok for reply in session.liveliness().get(key, timeout=0.5)):
            return True
        if time.monotonic() >= end:
            return False
        time.sleep(0.05)
