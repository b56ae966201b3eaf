"""Security of the operator link (DESIGN §4): Zenoh TLS, authentication and access control.

``[link.security]`` of hil.toml picks a mode:

* ``off``: plain ``tcp/`` (the shipped default on a loopback endpoint);
* ``tls-password``: the gateway proves itself with a TLS server certificate, every client
  with a user name and password (Zenoh ``usrpwd``; the gateway checks a dictionary file);
* ``mtls``: mutual TLS, every client shows a certificate signed by the CA, its common name (CN)
  is its identity;
* ``auto``: ``off`` when every endpoint is loopback and plain, ``mtls`` otherwise.

With security on, ``tcp/HOST:PORT`` endpoints become ``tls/HOST:PORT`` and the gateway (the only
listener) enables an access-control list, default deny: the console identity may do anything
under ``hil/<rig>/**``; any other authenticated identity (a monitor) may only subscribe, query
and receive there, so its puts on ``can/down``, ``ref`` and ``fault/**`` are dropped.
Every process builds its Zenoh config through ``LinkSecurity.from_config(cfg)`` and
``protocol.link.session_config(..., security=...)``; rig-side processes other than the gateway
(the emulator's fault listener) connect as the console identity, as they publish ``fault/ack``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from protocol.endpoints import host_of, is_loopback, split_endpoints
from protocol.errors import ConfigError

if TYPE_CHECKING:
    import zenoh

MODES = ("auto", "off", "tls-password", "mtls")
SECURE_DEFAULT = "mtls"
ACL_MESSAGES = ("put", "delete", "declare_subscriber", "declare_queryable", "query", "reply",
                "liveliness_token", "liveliness_query", "declare_liveliness_subscriber")
READ_MESSAGES = ("declare_subscriber", "query", "liveliness_query",
                 "declare_liveliness_subscriber")
PROTECTED = ("can/down", "ref", "fault/**")
KEYS_HINT = "generate a test set with `hil keys`"


class SecurityError(ConfigError):
    """A ``[link.security]`` setting that cannot work (``hil.toml: link.security.KEY = ...``)."""

    def __init__(self, key: str, value: object, rule: str) -> None:
        super().__init__("hil.toml", f"link.security.{key}", value, rule)


@dataclass(frozen=True)
class LinkSecurity:
    """The resolved ``[link.security]`` of one process (``mode`` is never ``auto`` here)."""

    mode: str = "off"
    rig: str = "bench1"
    ca_file: str = ""
    listen_cert_file: str = ""
    listen_key_file: str = ""
    connect_cert_file: str = ""
    connect_key_file: str = ""
    user: str = ""
    password: str = ""
    dictionary_file: str = ""
    console_identity: str = "console"
    requested: str = "off"

    @classmethod
    def from_config(cls, cfg: dict[str, Any], endpoints: list[str] | None = None) -> LinkSecurity:
        """The security of ``cfg`` (validated hil.toml) for ``endpoints`` (default
        ``link.endpoint``); ``auto`` becomes ``off`` on plain loopback endpoints, else mtls."""
        sec = dict(cfg["link"].get("security") or {"mode": "off"})
        endpoints = split_endpoints(endpoints or cfg["link"]["endpoint"])
        requested = sec.pop("mode", "off")
        if requested not in MODES:
            raise SecurityError("mode", requested, "must be one of " + ", ".join(MODES))
        mode = requested
        if mode == "auto":
            plain_loopback = all(is_loopback(e) and not e.startswith("tls/") for e in endpoints)
            mode = "off" if plain_loopback else SECURE_DEFAULT
        fields = {k: str(v) for k, v in sec.items() if k in cls.__dataclass_fields__}
        out = cls(mode=mode, rig=cfg["rig"]["name"], requested=requested, **fields)
        out.endpoints(endpoints)  # reject endpoints the mode cannot carry
        return out

    @property
    def on(self) -> bool:
        return self.mode != "off"

    def exposed(self, endpoints: list[str]) -> list[str]:
        """The endpoints others than local processes may reach while security is off (not
        loopback): anyone there can command the rig."""
        return [] if self.on else [e for e in endpoints if not is_loopback(e)]

    def endpoints(self, endpoints: list[str]) -> list[str]:
        """The locators to use: ``tcp/`` -> ``tls/`` with security on; raises SecurityError
        for a protocol that cannot carry TLS, or ``tls/`` with security off."""
        out = []
        for endpoint in endpoints:
            proto, _ = host_of(endpoint)
            if not self.on:
                if proto == "tls":
                    raise SecurityError("mode", self.requested,
                                        f"endpoint {endpoint} needs TLS: use tls-password or mtls")
                out.append(endpoint)
            elif proto == "tcp":
                out.append("tls/" + endpoint.partition("/")[2])
            elif proto == "tls":
                out.append(endpoint)
            else:
                raise SecurityError("mode", self.requested, f"endpoint {endpoint}: {proto}/ "
                                    "cannot carry TLS; use a tcp/ or tls/ endpoint")
        return out

    # -- Zenoh configuration ----------------------------------------------------------------------

    def _file(self, key: str) -> str:
        value = getattr(self, key)
        if not value:
            raise SecurityError(key, value, f"needed by mode {self.mode} ({KEYS_HINT})")
        path = Path(value)
        if not path.is_file():
            raise SecurityError(key, value, "no such file")
        try:
            path.open("rb").close()
        except OSError as err:
            raise SecurityError(key, value, f"cannot read it: {err.strerror}") from None
        return str(path)

    def _text(self, key: str) -> str:
        value = getattr(self, key)
        if not value:
            raise SecurityError(key, value, f"needed by mode {self.mode} on a client")
        return value

    def tls_settings(self, listen: bool) -> dict[str, Any]:
        """``transport/link/tls`` of the gateway (``listen``) or of a client."""
        if listen:
            tls: dict[str, Any] = {"listen_certificate": self._file("listen_cert_file"),
                                   "listen_private_key": self._file("listen_key_file"),
                                   "enable_mtls": self.mode == "mtls"}
            if self.mode == "mtls":
                tls["root_ca_certificate"] = self._file("ca_file")
            return tls
        tls = {"root_ca_certificate": self._file("ca_file"), "verify_name_on_connect": True,
               "enable_mtls": self.mode == "mtls"}
        if self.mode == "mtls":
            tls["connect_certificate"] = self._file("connect_cert_file")
            tls["connect_private_key"] = self._file("connect_key_file")
        return tls

    def auth_settings(self, listen: bool) -> dict[str, Any] | None:
        """``transport/auth/usrpwd`` (tls-password only)."""
        if self.mode != "tls-password":
            return None
        if listen:
            return {"dictionary_file": self._file("dictionary_file")}
        return {"user": self._text("user"), "password": self._text("password")}

    def acl(self) -> dict[str, Any]:
        """The gateway's ``access_control``: default deny; the console identity may do anything
        under ``hil/<rig>/**``, any other authenticated identity only read there."""
        scope = [f"hil/{self.rig}/**"]
        ident = "cert_common_names" if self.mode == "mtls" else "usernames"
        return {
            "enabled": True,
            "default_permission": "deny",
            "rules": [
                {"id": "command", "permission": "allow", "flows": ["ingress", "egress"],
                 "messages": list(ACL_MESSAGES), "key_exprs": scope},
                {"id": "read", "permission": "allow", "flows": ["ingress"],
                 "messages": list(READ_MESSAGES), "key_exprs": scope},
                {"id": "deliver", "permission": "allow", "flows": ["egress"],
                 "messages": list(ACL_MESSAGES), "key_exprs": scope},
            ],
            "subjects": [{"id": "console", ident: [self.console_identity]},
                         {"id": "authenticated"}],
            "policies": [{"id": "console", "rules": ["command"], "subjects": ["console"]},
                         {"id": "others", "rules": ["read", "deliver"],
                          "subjects": ["authenticated"]}],
        }

    def apply(self, cfg: zenoh.Config, listen: bool) -> None:
        """Insert TLS, authentication and (on the gateway) the ACL into ``cfg``."""
        if not self.on:
            return
        cfg.insert_json5("transport/link/tls", json.dumps(self.tls_settings(listen)))
        auth = self.auth_settings(listen)
        if auth is not None:
            cfg.insert_json5("transport/auth/usrpwd", json.dumps(auth))
        if listen:
            cfg.insert_json5("access_control", json.dumps(self.acl()))

    def describe(self, listen: bool) -> str:
        """One line for the log: the mode and, on the gateway, the active rules."""
        if not self.on:
            why = " (auto: loopback endpoint)" if self.requested == "auto" else ""
            return f"security off{why}"
        how = ("mutual TLS, identity = certificate CN" if self.mode == "mtls"
               else "TLS + user/password, identity = user name")
        if not listen:
            who = self.user if self.mode == "tls-password" else Path(self.connect_cert_file).name
            return f"security {self.mode} ({how}) as {who}"
        keys = ", ".join(f"hil/{self.rig}/{k}" for k in PROTECTED)
        return (f"security {self.mode} ({how}); ACL default deny: '{self.console_identity}' may "
                f"put/declare under hil/{self.rig}/**, other authenticated identities may only "
                f"subscribe/query (their puts on {keys} are dropped)")
