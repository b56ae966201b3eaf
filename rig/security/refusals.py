"""The gateway's log of what the link's security refused (DESIGN §4).

Zenoh 1.10 tells refusals only through its own (Rust) log, which it writes to file descriptor
1: failed TLS handshakes (``zenoh_link_tls``, warn: e.g. "peer sent no certificates"), failed
user/password checks (``...establishment::accept``, debug: "Invalid password", "Expected
extension"), and each message the access-control list drops (``zenoh::net::routing::
interceptor``, trace: "Msg intercepted!", without naming the sender or the key: the lines
that name them are at trace level for *every* message, allowed ones included, far too many to
log at 500 Hz). ``RefusalLog`` routes that log into a pipe read by a thread of its own (Python's
own stdout moves to a copy of the old descriptor), turns those lines into gateway log lines,
and names who is connected from Zenoh's link events: a certificate's CN under mtls; under
tls-password Zenoh does not report the user name of a link, only its address and Zenoh id.
"""

from __future__ import annotations

import io
import os
import re
import select
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

from protocol.security import RIGHTS, LinkSecurity

ZENOH_LOG_FILTER = ",".join((
    "warn",
    "zenoh::net::routing::hat=error",               # "Gossip is disabled" on every peer start
    "zenoh_link_tls::unicast=debug",                # accepted TLS connections, with their CN
    "zenoh_transport::unicast::establishment::accept=debug",  # usrpwd refusals
    "zenoh::net::routing::interceptor=trace",       # "Msg intercepted!": one per dropped message
    "zenoh::net::routing::interceptor::access_control=info",  # not its per-message trace
))
ANSI = re.compile(r"\x1b\[[0-9;]*m")
LINE = re.compile(r"^\S+\s+(?P<level>TRACE|DEBUG|INFO|WARN|ERROR)\s+(?:(?P<thread>\S+)\s+)?"
                  r"ThreadId\(\d+\)\s+(?P<target>[\w:]+):\s(?P<msg>.*)$")
ACCEPTED = re.compile(r"Accepted TLS connection on \S+: (?P<peer>\S+?)\. Common Name: "
                      r"(?P<cn>.*?)\.?$")
REPORT_PERIOD_S = 1.0


def _clean(msg: str) -> str:
    """A Zenoh message without its source location and hints."""
    msg = re.sub(r" at /\S+\.rs:\d+\.?", "", msg)
    return msg.split(" Hint:")[0].strip().rstrip(".")


class RefusalLog:
    """Turns Zenoh's refusal lines into ``log`` lines; ``start()`` before opening the session,
    ``watch(session)`` after, ``close()`` at the end. Counts what it saw in ``counts``."""

    def __init__(self, security: LinkSecurity, log: Callable[[str], None]) -> None:
        self.security, self._log = security, log
        self._log_lock = threading.Lock()
        self.counts = {"refused_connections": 0, "acl_dropped": 0}
        self._links: dict[str, tuple[str | None, str]] = {}   # zid -> (identity, address)
        self._peer_of_thread: dict[str, str] = {}
        self._pending_drops = 0
        self._last_report = 0.0
        self._lock = threading.Lock()
        self._listener: Any = None
        self._saved_fd: int | None = None
        self._read_fd: int | None = None
        self._thread: threading.Thread | None = None

    def log(self, text: str) -> None:
        """One line through the gateway's log (the reader and Zenoh's threads both log)."""
        with self._log_lock:
            self._log(text)

    # -- lifecycle ------------------------------------------------------------------------------

    def start(self) -> RefusalLog:
        """Send Zenoh's log (descriptor 1) into a pipe; Python's stdout keeps the old target."""
        import zenoh

        sys.stdout.flush()
        self._saved_fd = os.dup(1)
        self._read_fd, write_fd = os.pipe()
        os.dup2(write_fd, 1)
        os.close(write_fd)
        sys.stdout = io.TextIOWrapper(os.fdopen(os.dup(self._saved_fd), "wb", buffering=0),
                                      encoding="utf-8", errors="replace", line_buffering=True,
                                      write_through=True)
        self._thread = threading.Thread(target=self._read, name="zenoh-log", daemon=True)
        self._thread.start()
        zenoh.init_log_from_env_or(ZENOH_LOG_FILTER)
        return self

    def watch(self, session: Any) -> None:
        """Follow the links of ``session`` (the gateway's) to name who connects."""
        self._listener = session.info.declare_link_events_listener(self._on_link, history=True)

    def close(self) -> None:
        """Report what is pending, stop following links and put descriptor 1 back."""
        if self._listener is not None:
            try:
                self._listener.undeclare()
            except Exception:  # noqa: BLE001 - the session may be closed already
                pass
            self._listener = None
        if self._saved_fd is not None:
            sys.stdout.flush()
            os.dup2(self._saved_fd, 1)   # closes the pipe's write end: the reader sees EOF
            os.close(self._saved_fd)
            self._saved_fd = None
        if self._thread is not None:
            self._thread.join(2.0)
        self._report_drops(force=True)

    # -- links ----------------------------------------------------------------------------------

    def _on_link(self, event: Any) -> None:
        import zenoh

        link = event.link
        zid, identity, peer = str(link.zid), link.auth_identifier, str(link.dst)
        if event.kind == zenoh.SampleKind.PUT:
            with self._lock:
                self._links[zid] = (identity, peer)
            self.log(f"security: {self._who(identity, peer, zid)} connected, "
                     f"{self._role(identity)}")
        else:
            with self._lock:
                self._links.pop(zid, None)
            self.log(f"security: {self._who(identity, peer, zid)} disconnected")

    def _who(self, identity: str | None, peer: str, zid: str) -> str:
        if identity:
            return f"'{identity}' from {peer} (zid {zid})"
        return f"a session from {peer} (zid {zid})"

    def _role(self, identity: str | None) -> str:
        if self.security.mode != "mtls":
            return f"user name not reported by Zenoh: puts only by {self.security.rights()}"
        role = self.security.role_of(identity)
        if role is None:
            return "no role's identity: read-only (its puts are dropped by the ACL)"
        return f"the {role} identity: may put {', '.join(RIGHTS[role][0])}"

    def _suspects(self) -> str:
        with self._lock:
            links = dict(self._links)
        if self.security.mode == "mtls":
            sessions = [f"'{ident}' from {peer}" for ident, peer in links.values()]
            return "one of " + (", ".join(sessions) or "the sessions already gone")
        sessions = [f"{peer} (zid {zid})" for zid, (_, peer) in links.items()]
        return "a session; connected: " + (", ".join(sessions) or "none")

    # -- Zenoh's log ------------------------------------------------------------------------------

    def _read(self) -> None:
        assert self._read_fd is not None
        buf = b""
        with os.fdopen(self._read_fd, "rb", buffering=0) as pipe:
            while True:
                ready, _, _ = select.select([pipe], [], [], REPORT_PERIOD_S)
                if ready:
                    chunk = pipe.read(65536)
                    if not chunk:
                        break
                    *lines, buf = (buf + chunk).split(b"\n")
                    for line in lines:
                        self.line(line.decode("utf-8", "replace"))
                self._report_drops()

    def line(self, text: str) -> None:
        """Handle one line of Zenoh's log."""
        text = ANSI.sub("", text).rstrip()
        if not text:
            return
        m = LINE.match(text)
        if m is None:
            self.log(f"zenoh: {text}")
            return
        level, thread, target = m["level"], m["thread"] or "", m["target"]
        msg = _clean(m["msg"])
        if target == "zenoh::net::routing::interceptor" and "intercepted" in msg:
            with self._lock:
                self._pending_drops += 1
                self.counts["acl_dropped"] += 1
            self._report_drops()
        elif target.startswith("zenoh_link_tls"):
            accepted = ACCEPTED.search(msg)
            if accepted:
                self._peer_of_thread[thread] = accepted["peer"]
            elif level in ("WARN", "ERROR"):
                hint = " (not TLS: a client with security off?)" if "corrupt message" in msg \
                    else ""
                self._refused(None, f"TLS handshake failed: {msg}{hint}")
        elif target.endswith("establishment::accept"):
            peer = self._peer_of_thread.pop(thread, None)
            if "UsrPwd" in msg and "Invalid" in msg:
                self._refused(peer, f"wrong user name or password ({msg})")
            elif "UsrPwd" in msg and "Expected extension" in msg:
                self._refused(peer, "no user name and password given")
            elif level in ("WARN", "ERROR"):
                self._refused(peer, msg)
        elif level in ("WARN", "ERROR"):
            self.log(f"zenoh: {level} {target}: {msg}")

    def _refused(self, peer: str | None, why: str) -> None:
        self.counts["refused_connections"] += 1
        where = f" from {peer}" if peer else ""
        self.log(f"security: refused a connection{where}: {why}")

    def _report_drops(self, force: bool = False) -> None:
        now = time.monotonic()
        with self._lock:
            n = self._pending_drops
            if not n or (not force and now - self._last_report < REPORT_PERIOD_S):
                return
            self._pending_drops, self._last_report = 0, now
        self.log(f"security: ACL refused {n} message{'s' if n > 1 else ''} from "
                 f"{self._suspects()} (puts under hil/{self.security.rig}/ only by "
                 f"{self.security.rights()})")
