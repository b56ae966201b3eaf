"""Security of the operator link (DESIGN §4): Zenoh TLS, authentication and access control.

``[link.security]`` of hil.toml picks a mode:

* ``off``: plain ``tcp/`` (the shipped default on a loopback endpoint);
* ``tls-password``: the gateway proves itself with a TLS server certificate, every client
  with a user name and password (Zenoh ``usrpwd``; the gateway checks a dictionary file);
* ``mtls``: mutual TLS, every client shows a certificate signed by the CA, its common name (CN)
  is its identity;
* ``auto``: ``off`` when every endpoint is loopback and plain, ``mtls`` otherwise.

With security on, ``tcp/HOST:PORT`` endpoints become ``tls/HOST:PORT`` and the gateway (the only
listener) enables an access-control list, default deny. Every process connects as the identity
of its role (ROLES: console, controller, rig, monitor), each with its own certificate (or user
and password), and may put only what that role sends (RIGHTS): the console the operator
reference and fault requests, the controller frames and its telemetry, the rig fault
acknowledgements, ground truth and its records; every authenticated identity may subscribe,
query and receive under ``hil/<rig>/**``, so a monitor's puts are dropped. With ``keys_dir``
(``hil keys --out``) a process finds its own files there by its identity: no host needs another
identity's private key. Every process builds its Zenoh config through
``LinkSecurity.from_config(cfg, role=...)`` and ``protocol.sessions.session_config``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from protocol.endpoints import host_of, is_loopback, split_endpoints
from protocol.errors import ConfigError
from protocol.faults import KINDS

if TYPE_CHECKING:
    import zenoh

MODES = ("auto", "off", "tls-password", "mtls")
SECURE_DEFAULT = "mtls"
ACL_MESSAGES = ("put", "delete", "declare_subscriber", "declare_queryable", "query", "reply",
                "liveliness_token", "liveliness_query", "declare_liveliness_subscriber")
READ_MESSAGES = ("declare_subscriber", "query", "liveliness_query",
                 "declare_liveliness_subscriber")
ROLES = ("console", "controller", "rig", "monitor")
FAULT_REQUEST = "fault/<kind>"  # fault/ of every kind of protocol.faults.KINDS (not fault/ack)
RIGHTS = {  # role -> (keys it may put, keys it may answer queries on, its liveliness tokens)
    "console": (("ref", FAULT_REQUEST, "reset"), (), ("alive/console",)),
    "controller": (("can/down", "telemetry/controller"), (), ("alive/*",)),
    "rig": (("fault/ack", "telemetry/truth/**", "records/**"), ("records/**",),
            ("alive/emulator", "alive/rig")),
}
KEYS_HINT = "generate a test set with `hil keys`"
CA_FILE = "ca.pem"  # the names of a `hil keys` folder (keys_dir)
SERVER_IDENTITY = "gateway"
DICTIONARY_FILE = "passwords.txt"


def identity_files(identity: str) -> tuple[str, str, str]:
    """(certificate, private key, password) file names of ``identity`` in a keys folder."""
    return f"{identity}.pem", f"{identity}-key.pem", f"{identity}.password"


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
    keys_dir: str = ""
    console_identity: str = "console"
    controller_identity: str = "controller"
    rig_identity: str = "rig"
    role: str = "console"
    requested: str = "off"

    @classmethod
    def from_config(cls, cfg: dict[str, Any], endpoints: list[str] | None = None,
                    role: str = "console") -> LinkSecurity:
        """The security of ``cfg`` (validated hil.toml) for ``endpoints`` (default
        ``link.endpoint``) of a process in ``role`` (ROLES; the gateway's is ignored); ``auto``
        becomes ``off`` on plain loopback endpoints, else mtls. Files left empty are taken from
        ``keys_dir`` by the role's identity (``hil keys`` names)."""
        if role not in ROLES:
            raise ValueError(f"role {role!r}: must be one of {ROLES}")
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
        out = cls(mode=mode, rig=cfg["rig"]["name"], requested=requested, role=role, **fields)
        out = out._from_keys_dir()
        out.endpoints(endpoints)  # reject endpoints the mode cannot carry
        return out

    @property
    def identity(self) -> str:
        """The identity this process connects as: its role's."""
        return self.identity_of(self.role)

    def identity_of(self, role: str) -> str:
        """The identity of ``role``: ``<role>_identity`` (a role without rights: its name)."""
        return str(getattr(self, f"{role}_identity", role))

    def _from_keys_dir(self) -> LinkSecurity:
        """Empty file settings (and a tls-password client's user and password) from
        ``keys_dir``: ca.pem, gateway.pem, <identity>.pem, <identity>.password ..."""
        if not self.keys_dir:
            return self
        base, me = Path(self.keys_dir), self.identity
        server_cert, server_key, _ = identity_files(SERVER_IDENTITY)
        cert, key, password_file = identity_files(me)
        defaults = {"ca_file": CA_FILE, "listen_cert_file": server_cert,
                    "listen_key_file": server_key, "dictionary_file": DICTIONARY_FILE,
                    "connect_cert_file": cert, "connect_key_file": key}
        found = {k: str(base / name) for k, name in defaults.items() if not getattr(self, k)}
        if self.mode == "tls-password" and not self.user:
            found["user"] = me
        password = base / password_file
        if self.mode == "tls-password" and not self.password and password.is_file():
            found["password"] = password.read_text().strip()
        return replace(self, **found)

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
        """The gateway's ``access_control``: default deny; each role's identity may put (and
        answer, and hold liveliness tokens) only on its RIGHTS, every authenticated identity
        subscribe, query and receive under ``hil/<rig>/**``."""
        scope = f"hil/{self.rig}"
        ident = "cert_common_names" if self.mode == "mtls" else "usernames"
        rules: list[dict[str, Any]] = [
            {"id": "read", "permission": "allow", "flows": ["ingress"],
             "messages": list(READ_MESSAGES), "key_exprs": [f"{scope}/**"]},
            {"id": "deliver", "permission": "allow", "flows": ["egress"],
             "messages": list(ACL_MESSAGES), "key_exprs": [f"{scope}/**"]},
        ]
        subjects: list[dict[str, Any]] = [{"id": "authenticated"}]
        policies: list[dict[str, Any]] = [{"id": "everyone", "rules": ["read", "deliver"],
                                           "subjects": ["authenticated"]}]
        for role, (puts, answers, tokens) in RIGHTS.items():
            grants = [("put", ["put", "delete"], puts), ("answer", ["declare_queryable", "reply"],
                      answers), ("alive", ["liveliness_token"], tokens)]
            ids = []
            for name, messages, keys in grants:
                if keys:
                    ids.append(f"{role}-{name}")
                    rules.append({"id": ids[-1], "permission": "allow", "flows": ["ingress"],
                                  "messages": messages,
                                  "key_exprs": [f"{scope}/{k}" for k in _expanded(keys)]})
            subjects.append({"id": role, ident: [self.identity_of(role)]})
            policies.append({"id": role, "rules": ids, "subjects": [role]})
        return {"enabled": True, "default_permission": "deny", "rules": rules,
                "subjects": subjects, "policies": policies}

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
            return f"security {self.mode} ({how}) as {who} ({self.role})"
        return (f"security {self.mode} ({how}); ACL default deny: puts under hil/{self.rig}/ "
                f"only by {self.rights()}; every authenticated identity may subscribe/query")

    def role_of(self, identity: str | None) -> str | None:
        """The role (RIGHTS) whose identity ``identity`` is, None for a read-only one."""
        return next((role for role in RIGHTS if self.identity_of(role) == identity), None)

    def rights(self) -> str:
        """"'console' on ref, fault/<kind>; ..." for every role with rights."""
        return "; ".join(f"'{self.identity_of(role)}' on " + ", ".join(puts)
                         for role, (puts, _, _) in RIGHTS.items())


def _expanded(keys: tuple[str, ...]) -> list[str]:
    """The key expressions of RIGHTS keys: FAULT_REQUEST as one per fault kind."""
    out = []
    for key in keys:
        out += [f"fault/{kind}" for kind in KINDS] if key == FAULT_REQUEST else [key]
    return out
