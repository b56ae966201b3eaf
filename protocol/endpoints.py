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
    proto, _, rest = endpoint.partition("/")
    address = rest.split("?")[0].split("#")[0]
    if address.startswith("["):
        return proto, address[1:].partition("]")[0]
    host, sep, _port = address.rpartition(":")
    return proto, host if sep else address


def is_loopback(endpoint: str) -> bool:
    """True for an endpoint on ``localhost``, ``127.0.0.0/8`` or ``::1``."""
    _, host = host_of(endpoint)
    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False
