"""Link security (DESIGN §4): TLS, authentication and the gateway's ACL, with real sessions.

`hil keys` writes a CA and certificates into tmp; `hil gateway` (and `hil emulator --zenoh`) run
as subprocesses with security on through --set; the test's own Zenoh sessions act as the
console, a read-only monitor and intruders. A udp_multicast bus on the test's port is the rig
bus: an intruder's frame must never show up there, nor its fault be acknowledged or applied.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest
import zenoh

from protocol.errors import LinkError
from protocol.frames import message
from protocol.link import FaultAck, FaultCommand, LinkKeys
from protocol.security import LinkSecurity
from protocol.sessions import client_session, session_config, wait_alive
from rig import config
from rig.console.faults import FaultTimeout, send_fault
from tests.conftest import REPO, start_hil, stop

pytestmark = [pytest.mark.timeout(120), pytest.mark.slow, pytest.mark.rig]

HEARTBEAT_GATEWAY = message("HEARTBEAT_GATEWAY").frame_id
PROBE_ID = 0x7AB           # not in the DBC: nothing else on the rig bus sends it
KEYS = LinkKeys("bench1")


def hil(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "rig.cli.main", *args], cwd=REPO,
                          capture_output=True, text=True, timeout=60)


@pytest.fixture(scope="module")
def keys(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("keys")
    proc = hil("keys", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    assert '[link.security]' in proc.stdout and f'keys_dir = "{out}"' in proc.stdout
    assert "# console host: ca.pem console.pem console-key.pem console.password controller.pem" \
        in proc.stdout, proc.stdout
    assert "# rig host: ca.pem gateway.pem gateway-key.pem passwords.txt rig.pem" in proc.stdout
    for name in ("console", "controller", "rig", "monitor"):
        assert (out / f"{name}.password").stat().st_mode & 0o077 == 0, name
    other = out / "other-ca"     # a second CA: its "console" certificate is a forgery
    assert hil("keys", "--out", str(other), "--names", "console").returncode == 0
    return out


def passwords(keys: Path) -> dict[str, str]:
    return dict(line.split(":", 1) for line in (keys / "passwords.txt").read_text().split())


def gateway_sets(port: int, mode: str, keys: Path) -> list[str]:
    sets = [f"link.endpoint=tcp/127.0.0.1:{port - 20000}", "link.forward_delay_s=0.0",
            f"link.security.mode={mode}", f"link.security.keys_dir={keys}"]
    return sets  # every process finds its own identity's files there


def client(port: int, mode: str, keys: Path, *sets: str) -> dict:
    """The hil.toml of a console-site process: the gateway's settings with ``sets`` on top."""
    return config.load(REPO / "hil.toml", [*gateway_sets(port, mode, keys), *sets,
                                           "link.connect_timeout_s=1.5"])


def start(name: str, port: int, tmp_path: Path, sets: list[str], *extra: str) -> subprocess.Popen:
    args = [name, "--quiet", *extra]
    for item in sets:
        args += ["--set", item]
    return start_hil(*args, port=port, log=tmp_path / f"{name}.log")


def wait_log(path: Path, text: str, timeout_s: float = 15.0) -> str:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        log = path.read_text() if path.exists() else ""
        if text in log:
            return log
        time.sleep(0.1)
    pytest.fail(f"{path.name}: no {text!r} within {timeout_s} s:\n{log}")


def bus_of(cfg: dict) -> can.BusABC:
    """A console-side python-can bus with ``cfg``'s credentials (the controller's, unless
    ``cfg`` names its files), once can/up flows."""
    bus = can.Bus(interface="zenoh", channel="hil/bench1", endpoint=cfg["link"]["endpoint"],
                  connect_timeout_s=10.0, security=LinkSecurity.from_config(cfg, role="controller"))
    end = time.monotonic() + 10
    while time.monotonic() < end:
        frame = bus.recv(0.2)
        if frame is not None and frame.arbitration_id == HEARTBEAT_GATEWAY:
            return bus
    bus.shutdown()
    pytest.fail("no HEARTBEAT_GATEWAY through can/up")


def probes(rig_bus: can.BusABC, seconds: float) -> list[bytes]:
    """Payloads of PROBE_ID frames heard on the rig bus within ``seconds``."""
    out, end = [], time.monotonic() + seconds
    while time.monotonic() < end:
        frame = rig_bus.recv(0.05)
        if frame is not None and frame.arbitration_id == PROBE_ID:
            out.append(bytes(frame.data))
    return out


def cannot_connect(cfg: dict) -> None:
    security = LinkSecurity.from_config(cfg)
    with pytest.raises(zenoh.ZError):
        zenoh.open(session_config([cfg["link"]["endpoint"]], listen=False,
                                  connect_timeout_s=1.0, security=security)).close()


def test_mtls_each_identity_puts_only_what_its_role_sends(port, tmp_path, keys, test_bus):
    """The monitor reads only; the console may send faults but no frames; the controller's
    frames reach the rig bus (each process with its own certificate from keys_dir)."""
    gateway = start("gateway", port, tmp_path, gateway_sets(port, "mtls", keys),
                    "--summary", str(tmp_path / "gateway.json"))
    log_path = tmp_path / "gateway.log"
    try:
        wait_log(log_path, "ACL default deny")
        # no client certificate (server-verified TLS only), and a certificate from another CA
        cannot_connect(client(port, "tls-password", keys))
        cannot_connect(client(port, "mtls", keys, "link.security.connect_cert_file="
                              f"{keys / 'other-ca' / 'console.pem'}", "link.security."
                              f"connect_key_file={keys / 'other-ca' / 'console-key.pem'}"))
        # the monitor: reads can/up, but its frame and its fault go nowhere
        monitor_cfg = client(port, "mtls", keys,
                             f"link.security.connect_cert_file={keys / 'monitor.pem'}",
                             f"link.security.connect_key_file={keys / 'monitor-key.pem'}")
        monitor = bus_of(monitor_cfg)
        monitor.send(can.Message(arbitration_id=PROBE_ID, data=b"monitor", is_extended_id=False))
        assert probes(test_bus, 1.0) == []
        session = zenoh.open(session_config([monitor_cfg["link"]["endpoint"]], listen=False,
                                            security=LinkSecurity.from_config(monitor_cfg)))
        with pytest.raises(FaultTimeout):
            send_fault(session, KEYS, FaultCommand("delay", 0.9), 1.0)
        session.close()
        monitor.shutdown()
        log = wait_log(log_path, "ACL refused")
        # the console's certificate sends no frames; the controller's (the bus's role) does
        console = bus_of(client(port, "mtls", keys,
                                f"link.security.connect_cert_file={keys / 'console.pem'}",
                                f"link.security.connect_key_file={keys / 'console-key.pem'}"))
        console.send(can.Message(arbitration_id=PROBE_ID, data=b"console", is_extended_id=False))
        assert probes(test_bus, 1.0) == []
        console.shutdown()
        controller = bus_of(client(port, "mtls", keys))
        controller.send(can.Message(arbitration_id=PROBE_ID, data=b"ctrl",
                                    is_extended_id=False))
        assert probes(test_bus, 1.0) == [b"ctrl"]
        controller.shutdown()
        # the console may request faults, not forge their acknowledgements
        cfg = client(port, "mtls", keys)
        heard: list[bytes] = []
        forged = FaultAck("forged", "delay", 0.1, None, "emulator", 0.0).encode()
        sessions = [zenoh.open(session_config([cfg["link"]["endpoint"]], listen=False,
                                              security=LinkSecurity.from_config(cfg, role=role)))
                    for role in ("controller", "console")]  # a listener, the forger
        try:
            sessions[0].declare_subscriber(KEYS.fault_ack, lambda sample: heard.append(
                bytes(sample.payload.to_bytes())))
            time.sleep(0.5)
            sessions[1].put(KEYS.fault_ack, forged)
            time.sleep(1.0)
        finally:
            for session in sessions:
                session.close()
        assert heard == [], "a forged acknowledgement went through"
        assert hil("fault", "delay", "0.3", *sum((["--set", s] for s in gateway_sets(
            port, "mtls", keys)), [])).returncode == 0
    finally:
        assert stop(gateway) == 0
    log = log_path.read_text()
    assert "refused a connection: TLS handshake failed: peer sent no certificates" in log, log
    assert "refused a connection: TLS handshake failed: invalid peer certificate" in log, log
    assert "'monitor' from tls/127.0.0.1:" in log and "read-only" in log
    assert "'controller' from tls/127.0.0.1:" in log and "may put can/down" in log, log
    assert "ACL refused" in log and "'monitor' from tls/" in log
    assert "only by 'console' on ref, fault/<kind>, reset; 'controller' on can/down" in log, log
    summary = json.loads((tmp_path / "gateway.json").read_text())
    assert summary["counts"]["down_frames"] == 1                 # the controller's probe only
    assert [(f["kind"], f["value"]) for f in summary["faults"]] == [("delay", 0.3)]
    assert summary["security"]["acl_dropped"] >= 2 and summary["security"]["mode"] == "mtls"


def test_tls_password_each_user_puts_only_what_its_role_sends(port, tmp_path, keys, test_bus):
    """Users and passwords from keys_dir by identity: the monitor's frame and faults go
    nowhere; the controller's frame and the console's fault do (acknowledged by the rig)."""
    sets = gateway_sets(port, "tls-password", keys)
    gateway = start("gateway", port, tmp_path, sets, "--summary", str(tmp_path / "gateway.json"))
    emulator = start("emulator", port, tmp_path, sets, "--zenoh", "--duration", "40")
    log_path = tmp_path / "gateway.log"
    try:
        wait_log(log_path, "ACL default deny")
        cannot_connect(client(port, "tls-password", keys, "link.security.password=guess"))
        cannot_connect(client(port, "tls-password", keys, "link.security.user=nobody"))
        monitor_cfg = client(port, "tls-password", keys, "link.security.user=monitor",
                             f"link.security.password={passwords(keys)['monitor']}")
        monitor = bus_of(monitor_cfg)
        monitor.send(can.Message(arbitration_id=PROBE_ID, data=b"monitor", is_extended_id=False))
        session = zenoh.open(session_config([monitor_cfg["link"]["endpoint"]], listen=False,
                                            security=LinkSecurity.from_config(monitor_cfg)))
        assert wait_alive(session, KEYS.alive("emulator"), 15)
        for cmd in (FaultCommand("payload", 0.2), FaultCommand("delay", 0.9)):
            with pytest.raises(FaultTimeout):
                send_fault(session, KEYS, cmd, 1.0)
        session.close()
        assert probes(test_bus, 0.3) == []
        monitor.shutdown()
        console_cfg = client(port, "tls-password", keys)
        console = bus_of(console_cfg)  # the controller's user: the bus's role
        console.send(can.Message(arbitration_id=PROBE_ID, data=b"console", is_extended_id=False))
        assert probes(test_bus, 1.0) == [b"console"]
        session = zenoh.open(session_config([console_cfg["link"]["endpoint"]], listen=False,
                                            security=LinkSecurity.from_config(console_cfg)))
        ack = send_fault(session, KEYS, FaultCommand("payload", 0.1), 5.0)
        assert ack.by == "emulator" and ack.error is None
        session.close()
        console.shutdown()
        wait_log(log_path, "ACL refused")
    finally:
        assert stop(gateway) == 0
        assert stop(emulator) == 0
    log = log_path.read_text()
    assert log.count("wrong user name or password") >= 2, log
    assert "ACL refused" in log and "only by 'console' on ref" in log, log
    emulator_log = (tmp_path / "emulator.log").read_text()
    assert "fault payload 0.1 applied" in emulator_log and "payload 0.2" not in emulator_log
    summary = json.loads((tmp_path / "gateway.json").read_text())
    assert summary["counts"]["down_frames"] == 1 and summary["faults"] == []
    assert summary["security"]["refused_connections"] >= 2


def test_defaults_security_off_on_loopback_and_mtls_elsewhere():
    cfg = config.load(REPO / "hil.toml")
    assert LinkSecurity.from_config(cfg).mode == "off"
    assert LinkSecurity.from_config(cfg, ["tcp/10.1.2.3:7447"]).mode == "mtls"
    proc = hil("gateway", "--duration", "1", "--set", "link.endpoint=tcp/10.1.2.3:7447")
    assert proc.returncode == 2
    assert proc.stderr.strip() == ('error: hil.toml: link.security.listen_cert_file = "": needed '
                                   "by mode mtls (generate a test set with `hil keys`)")
    for endpoint in ("tcp/localhost:7447", "tcp/[::1]:7447", "tcp/127.0.0.2:7447"):
        assert LinkSecurity.from_config(cfg, [endpoint]).mode == "off"
    assert LinkSecurity.from_config(cfg, ["tls/127.0.0.1:7447"]).mode == "mtls"
    proc = hil("keys", "--names", "console,,monitor")
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1
    assert proc.stderr.startswith("error: keys: --names: '': must be")


def test_relative_paths_are_taken_from_the_config_file(tmp_path, monkeypatch):
    text = (REPO / "hil.toml").read_text().replace('ca_file = ""', 'ca_file = "k/ca.pem"')
    (tmp_path / "hil.toml").write_text(text)
    monkeypatch.chdir(REPO)
    cfg = config.load(tmp_path / "hil.toml", ["link.security.connect_cert_file=c.pem",
                                              "link.security.keys_dir=k"])
    assert cfg["link"]["security"]["keys_dir"] == str(REPO / "k")
    assert cfg["link"]["security"]["ca_file"] == str(tmp_path / "k" / "ca.pem")
    assert cfg["link"]["security"]["connect_cert_file"] == str(REPO / "c.pem")
    assert cfg["link"]["security"]["listen_cert_file"] == ""


def test_gateway_warns_when_security_is_off_on_an_endpoint_beyond_loopback(port, tmp_path):
    """Security off on tcp/0.0.0.0 (every interface, loopback among them): the gateway serves
    and says plainly that anyone who reaches it can command the rig."""
    link_port = port - 20000
    proc = hil("gateway", "--duration", "1", "--quiet", "--set", "link.security.mode=off",
               "--set", f"link.endpoint=tcp/0.0.0.0:{link_port}", "--set", f"bus.port={port}")
    assert proc.returncode == 0, proc.stderr
    warnings = [line for line in (proc.stdout + proc.stderr).splitlines() if "WARNING" in line]
    assert len(warnings) == 1, proc.stdout + proc.stderr
    assert f"security is off on tcp/0.0.0.0:{link_port}" in warnings[0]
    quiet = hil("gateway", "--duration", "1", "--quiet", "--set",
                f"link.endpoint=tcp/127.0.0.1:{link_port}", "--set", f"bus.port={port}")
    assert quiet.returncode == 0 and "WARNING" not in quiet.stdout + quiet.stderr


def connect_error(cfg: dict) -> str:
    """The LinkError a console-side session gets with ``cfg``'s endpoint and credentials."""
    with pytest.raises(LinkError) as caught:
        client_session(cfg, "console", connect_timeout_s=1.0).close()
    return str(caught.value)


def test_a_failed_tls_connection_says_why(port, tmp_path, keys):
    """Zenoh says only "Timeout!"; the console side names the cause: the gateway's certificate
    does not name the host dialled (127.0.0.2: the keys have only the default host names), it
    is not signed by the client's CA, or the gateway refused the client's certificate."""
    sets = gateway_sets(port, "mtls", keys)
    sets[0] = f"link.endpoint=tcp/127.0.0.2:{port - 20000}"
    gateway = start("gateway", port, tmp_path, sets)
    try:
        wait_log(tmp_path / "gateway.log", "ACL default deny")
        said = connect_error(client(port, "mtls", keys, sets[0]))
        assert "does not name 127.0.0.2 (it names localhost, 127.0.0.1, ::1)" in said, said
        assert "hil keys --hosts" in said and "Timeout" not in said, said

        other = keys / "other-ca"
        said = connect_error(client(port, "mtls", keys, sets[0], "link.security.ca_file="
                                       f"{other / 'ca.pem'}"))
        assert "not trusted by this client's CA" in said, said
    finally:
        stop(gateway)
    gateway = start("gateway", port, tmp_path, gateway_sets(port, "mtls", keys))
    try:
        wait_log(tmp_path / "gateway.log", "ACL default deny")
        said = connect_error(client(port, "mtls", keys, "link.security.connect_cert_file="
                                       f"{other / 'console.pem'}", "link.security."
                                       f"connect_key_file={other / 'console-key.pem'}"))
        assert "the gateway refused this client's certificate" in said, said
        assert "its CA did not sign this client's certificate" in said, said
        session = client_session(client(port, "mtls", keys), "console")  # the right one
        try:
            assert wait_alive(session, KEYS.alive("gateway"), 10), "it reaches the gateway"
        finally:
            session.close()
    finally:
        stop(gateway)
