"""Why a TLS connection to the gateway failed, in words a user can act on (DESIGN §4).

Zenoh reports a failed TLS client only as "Timeout!": a certificate that does not name the host
the client dialled and a client certificate the gateway refused look the same as a gateway that
is not there. :func:`diagnose` repeats the handshake with Python's ``ssl`` (the same CA, client
certificate and host name) and says which it was:

* nothing listens at HOST:PORT (the TCP connection fails);
* the gateway's certificate does not name HOST (it lists the names it has; ``hil keys --hosts``);
* the gateway's certificate is not signed by this client's CA;
* the gateway refused this client's certificate, and the alert it sent (unknown CA, bad or
  missing certificate); with TLS 1.3 that alert comes after the client's handshake, on the first
  read.
"""

from __future__ import annotations

import ipaddress
import socket
import ssl
from typing import TYPE_CHECKING

from protocol.endpoints import address_of

if TYPE_CHECKING:
    from protocol.security import LinkSecurity

HOSTS_HINT = "make the gateway's keys with `hil keys --hosts NAME,...` naming every host and " \
             "address clients dial"
NAME_MISMATCH = (62, 64)  # OpenSSL's X509_V_ERR_HOSTNAME_MISMATCH, X509_V_ERR_IP_ADDRESS_MISMATCH
ALERTS = {  # OpenSSL's reason for an alert the gateway sent -> what it means
    "TLSV1_ALERT_UNKNOWN_CA": "its CA did not sign this client's certificate",
    "TLSV1_ALERT_DECRYPT_ERROR": "its CA did not sign this client's certificate (the signature "
                                 "does not verify: another CA of the same name)",
    "SSLV3_ALERT_BAD_CERTIFICATE": "it found this client's certificate bad",
    "TLSV13_ALERT_CERTIFICATE_REQUIRED": "this client sent no certificate",
    "SSLV3_ALERT_CERTIFICATE_EXPIRED": "this client's certificate has expired",
    "TLSV1_ALERT_ACCESS_DENIED": "this client's identity is not allowed",
}


def diagnose(endpoint: str, security: LinkSecurity, timeout_s: float = 3.0) -> str | None:
    """What stops a TLS client with ``security`` at ``endpoint`` (``tls/HOST:PORT``), or None
    when the handshake and a first read pass (the cause is beyond TLS)."""
    proto, host, port = address_of(endpoint)
    if proto != "tls" or port is None:
        return None
    try:
        context = _context(security, verify=True)
    except (OSError, ssl.SSLError) as err:
        return f"this client's TLS files cannot be used: {err}"
    try:
        with socket.create_connection((host, port), timeout=timeout_s) as raw:
            with context.wrap_socket(raw, server_hostname=host) as tls:
                return _first_read(tls)
    except ssl.SSLCertVerificationError as err:
        return _verify_failure(err, host, port, security, timeout_s)
    except ssl.SSLError as err:
        return _refused(err) or f"the TLS handshake failed: {err.reason or err}"
    except OSError as err:
        return f"nothing accepts connections at {host}:{port} ({err.strerror or err})"


def _context(security: LinkSecurity, verify: bool) -> ssl.SSLContext:
    context = ssl.SSLContext(ssl.PROTOCOL_TLS_CLIENT)
    if verify:
        context.load_verify_locations(security.ca_file)
    else:
        context.check_hostname = False
        context.verify_mode = ssl.CERT_NONE
    if security.mode == "mtls":
        context.load_cert_chain(security.connect_cert_file, security.connect_key_file)
    return context


def _first_read(tls: ssl.SSLSocket) -> str | None:
    """The gateway's verdict on the client certificate (TLS 1.3 sends it after the handshake):
    an alert, or nothing within the timeout (it waits for Zenoh's first message: accepted)."""
    try:
        tls.settimeout(1.0)
        tls.recv(1)
    except ssl.SSLError as err:
        return _refused(err) or f"the gateway closed the TLS session: {err.reason or err}"
    except TimeoutError:
        return None
    except OSError as err:
        return f"the gateway closed the connection after the TLS handshake ({err.strerror})"
    return None


def _refused(err: ssl.SSLError) -> str | None:
    reason = str(err.reason or "")
    if reason in ALERTS:
        return (f"the gateway refused this client's certificate: {ALERTS[reason]} "
                f"({reason.lower()}); use a certificate from the gateway's `hil keys` set")
    return None


def _verify_failure(err: ssl.SSLCertVerificationError, host: str, port: int,
                    security: LinkSecurity, timeout_s: float) -> str:
    if err.verify_code in NAME_MISMATCH:
        names = _names_of(host, port, security, timeout_s)
        listed = f" (it names {', '.join(names)})" if names else ""
        return f"the gateway's certificate does not name {host}{listed}: {HOSTS_HINT}"
    return (f"the gateway's certificate is not trusted by this client's CA "
            f"({security.ca_file}: {err.verify_message}); use the ca.pem of the gateway's "
            "`hil keys` set")


def _names_of(host: str, port: int, security: LinkSecurity, timeout_s: float) -> list[str]:
    """The host names and addresses in the gateway's certificate (unverified), [] if unread."""
    from cryptography import x509

    try:
        with socket.create_connection((host, port), timeout=timeout_s) as raw:
            with _context(security, verify=False).wrap_socket(raw) as tls:
                der = tls.getpeercert(binary_form=True)
        names = x509.load_der_x509_certificate(der).extensions.get_extension_for_class(
            x509.SubjectAlternativeName).value
    except (OSError, ssl.SSLError, ValueError, x509.ExtensionNotFound):
        return []
    return [*names.get_values_for_type(x509.DNSName),
            *(str(ip) for ip in names.get_values_for_type(x509.IPAddress)
              if isinstance(ip, ipaddress.IPv4Address | ipaddress.IPv6Address))]
