"""Zenoh endpoints of the operator link (``link.endpoint`` in hil.toml): parsing and locality."""

from __future__ import annotations

import ipaddress

ENDPOINT_ENV = "HIL_LINK_ENDPOINT"


def split_endpoints(endpoints: str | list[str] | tuple[str, ...]) -> list[str]:
    """``"tcp/a:1,tcp/b:2"`` or a list -> a list of Zenoh locators."""
    items = endpoints.split(",") if isinstance(endpoints, str) else list(endpoints)
    out = [e.strip() for e in items if e.strip()]
    if not out:
        raise ValueError("no Zenoh endpoint given")
    return out


def host_of(endpoint: str) -> tuple[str, str]:
    """``"tcp/127.0.0.1:7447#iface=lo"`` -> ("tcp", "127.0.0.1")."""
    proto, host, _ = address_of(endpoint)
    return proto, host


def address_of(endpoint: str) -> tuple[str, str, int | None]:
    """``"tcp/[::1]:7447?x#y"`` -> ("tcp", "::1", 7447); the port None when there is none."""
    proto, _, rest = endpoint.partition("/")
    address = rest.split("?")[0].split("#")[0]
    if address.startswith("["):
        host, _, tail = address[1:].partition("]")
        port = tail.lstrip(":")
    else:
        host, sep, port = address.rpartition(":")
        if not sep:
            host, port = address, ""
    return proto, host, int(port) if port.isdigit() else None


def is_loopback(endpoint: str) -> bool:
    """True for an endpoint on ``localhost``, ``127.0.0.0/8`` or ``::1``."""
    _, host = host_of(endpoint)
    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False
