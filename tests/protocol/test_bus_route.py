"""A host without a multicast route: opening the udp_multicast bus says, in one line, which route
to add; with it added the bus opens. Run in a network namespace of its own (skipped where one
cannot be made)."""

from __future__ import annotations

import subprocess
import sys
import uuid
from collections.abc import Iterator

import pytest

OPEN = """\
import sys
from protocol.bus import open_bus
from protocol.errors import LinkError
try:
    open_bus({"interface": "udp_multicast", "channel": sys.argv[1], "port": 43990,
              "receive_buffer_kib": 0})
except LinkError as err:
    print(err)
    sys.exit(3)
print("opened")
"""


def _ip(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["ip", *args], capture_output=True, text=True)


@pytest.fixture
def namespace() -> Iterator[str]:
    """A fresh network namespace with only its loopback interface up (no multicast route)."""
    name = f"hilroute-{uuid.uuid4().hex[:8]}"
    made = _ip("netns", "add", name)
    if made.returncode != 0:
        pytest.skip(f"cannot create a network namespace here: {made.stderr.strip()}")
    try:
        _ip("-n", name, "link", "set", "lo", "up")
        yield name
    finally:
        _ip("netns", "del", name)


def _open_in(namespace: str, channel: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["ip", "netns", "exec", namespace, sys.executable, "-c", OPEN, channel],
                          capture_output=True, text=True, timeout=60)


def test_no_multicast_route_names_the_route_to_add(namespace: str) -> None:
    done = _open_in(namespace, "239.74.163.9")
    assert done.returncode == 3, done.stdout + done.stderr
    line = done.stdout.strip()
    assert "\n" not in line and "ip route add 224.0.0.0/4 dev lo" in line, line
    assert "no multicast route" in line and "239.74.163.9" in line, line
    assert "not properly shut down" not in done.stderr and "Traceback" not in done.stderr

    assert _ip("-n", namespace, "route", "add", "224.0.0.0/4", "dev", "lo").returncode == 0
    done = _open_in(namespace, "239.74.163.9")
    assert done.returncode == 0 and done.stdout.strip() == "opened", done.stdout + done.stderr
