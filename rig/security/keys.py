"""Key material for a secured operator link (``hil keys``, DESIGN §4): a local CA, the gateway's
TLS server certificate, one client certificate per identity and a Zenoh password dictionary.

For test and lab setups: the CA key stays next to the certificates (mode 0600) so more
identities can be added by running ``hil keys`` again with the same ``--out``. Keys are ECDSA
P-256 in PKCS#8 PEM, which rustls (Zenoh's TLS) reads; certificates are X.509 v3.
"""

from __future__ import annotations

import datetime
import ipaddress
import os
import re
import secrets
from dataclasses import dataclass, field
from pathlib import Path

from protocol.errors import InputError
from protocol.security import (
    CA_FILE,
    DICTIONARY_FILE,
    RIGHTS,
    ROLES,
    SERVER_IDENTITY,
    identity_files,
)

CA_KEY = "ca-key.pem"
IDENTITY = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")
DEFAULT_NAMES = ROLES
HOST_FILES = {  # which host gets which files: no host holds another's private key
    "rig host": (CA_FILE, *identity_files(SERVER_IDENTITY)[:2], DICTIONARY_FILE,
                 *identity_files("rig")),
    "console host": (CA_FILE, *identity_files("console"), *identity_files("controller")),
}
DEFAULT_HOSTS = ("localhost", "127.0.0.1", "::1")


class KeysError(InputError):
    """Bad input to ``generate``, or a file it cannot write; one line naming the value and the
    rule (``keys: --days: 0: must be in [1, 36500]``)."""

    def __init__(self, message: str) -> None:
        super().__init__(f"keys: {message}")


@dataclass
class KeySet:
    """What ``generate`` wrote: paths (absolute) and the password of each identity."""

    out: Path
    ca: Path
    server_cert: Path
    server_key: Path
    dictionary: Path
    clients: dict[str, tuple[Path, Path]] = field(default_factory=dict)
    passwords: dict[str, str] = field(default_factory=dict)


def parse_names(text: str) -> list[str]:
    """``"console,monitor"`` -> identities; raises KeysError for an empty or bad name."""
    names = [n.strip() for n in text.split(",")]
    for name in names:
        if not IDENTITY.match(name):
            raise KeysError(f"--names: {name!r}: must be 1-64 letters, digits, '.', '-' or '_' "
                            "(starting with a letter or digit)")
        if name == SERVER_IDENTITY:
            raise KeysError(f"--names: {name!r} is the gateway's own certificate name")
    if len(set(names)) != len(names):
        raise KeysError(f"--names: {text!r}: a name is repeated")
    return names


def parse_hosts(text: str) -> list[str]:
    """``"localhost,10.0.0.2"`` -> the gateway certificate's host names and addresses."""
    hosts = [h.strip() for h in text.split(",")]
    for host in hosts:
        if not host or not re.match(r"^[A-Za-z0-9.:*-]+$", host):
            raise KeysError(f"--hosts: {host!r}: must be a host name or an IP address")
    return hosts


def _write(path: Path, data: bytes, private: bool = False) -> None:
    if private:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.chmod(path, 0o600)
    else:
        path.write_bytes(data)


def _name(common_name: str):  # noqa: ANN202 - cryptography's x509.Name
    from cryptography import x509
    from cryptography.x509.oid import NameOID

    return x509.Name([x509.NameAttribute(NameOID.ORGANIZATION_NAME, "flexhil"),
                      x509.NameAttribute(NameOID.COMMON_NAME, common_name)])


def _load_or_make_ca(out: Path, days: int):  # noqa: ANN202 - (certificate, key)
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec

    cert_path, key_path = out / CA_FILE, out / CA_KEY
    if cert_path.exists() and key_path.exists():
        try:
            cert = x509.load_pem_x509_certificate(cert_path.read_bytes())
            key = serialization.load_pem_private_key(key_path.read_bytes(), None)
        except ValueError as err:
            raise KeysError(f"{cert_path}: cannot reuse the CA there: {err}") from None
        return cert, key
    key = ec.generate_private_key(ec.SECP256R1())
    now = datetime.datetime.now(datetime.UTC)
    cert = (x509.CertificateBuilder().subject_name(_name("flexhil local CA"))
            .issuer_name(_name("flexhil local CA")).public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(now - datetime.timedelta(minutes=5))
            .not_valid_after(now + datetime.timedelta(days=days))
            .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
            .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True,
                                         content_commitment=False, key_encipherment=False,
                                         data_encipherment=False, key_agreement=False,
                                         encipher_only=False, decipher_only=False), critical=True)
            .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()),
                           critical=False)
            .sign(key, hashes.SHA256()))
    _write(cert_path, cert.public_bytes(serialization.Encoding.PEM))
    _write(key_path, _pem_key(key), private=True)
    return cert, key


def _pem_key(key) -> bytes:  # noqa: ANN001 - an EC private key
    from cryptography.hazmat.primitives import serialization

    return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())


def _issue(ca_cert, ca_key, common_name: str, server_hosts: list[str] | None,  # noqa: ANN001
           days: int, cert_path: Path, key_path: Path) -> None:
    """Write a leaf certificate for ``common_name`` signed by the CA: a TLS server certificate
    for ``server_hosts`` (subject alternative names), else a client certificate."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID

    key = ec.generate_private_key(ec.SECP256R1())
    now = datetime.datetime.now(datetime.UTC)
    builder = (x509.CertificateBuilder().subject_name(_name(common_name))
               .issuer_name(ca_cert.subject).public_key(key.public_key())
               .serial_number(x509.random_serial_number())
               .not_valid_before(now - datetime.timedelta(minutes=5))
               .not_valid_after(now + datetime.timedelta(days=days))
               .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
               .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=False,
                                            crl_sign=False, content_commitment=False,
                                            key_encipherment=False, data_encipherment=False,
                                            key_agreement=True, encipher_only=False,
                                            decipher_only=False), critical=True)
               .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(
                   ca_key.public_key()), critical=False))
    if server_hosts is not None:
        names: list[x509.GeneralName] = []
        for host in server_hosts:
            try:
                names.append(x509.IPAddress(ipaddress.ip_address(host)))
            except ValueError:
                names.append(x509.DNSName(host))
        builder = (builder.add_extension(x509.SubjectAlternativeName(names), critical=False)
                   .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH]),
                                  critical=False))
    else:
        builder = builder.add_extension(
            x509.ExtendedKeyUsage([ExtendedKeyUsageOID.CLIENT_AUTH]), critical=False)
    cert = builder.sign(ca_key, hashes.SHA256())
    _write(cert_path, cert.public_bytes(serialization.Encoding.PEM))
    _write(key_path, _pem_key(key), private=True)


def _read_dictionary(path: Path) -> dict[str, str]:
    if not path.exists():
        return {}
    out = {}
    for line in path.read_text().splitlines():
        user, sep, password = line.partition(":")
        if sep and user:
            out[user] = password
    return out


def generate(out: Path, names: list[str] = list(DEFAULT_NAMES),  # noqa: B006 - read only
             hosts: list[str] = list(DEFAULT_HOSTS), days: int = 365) -> KeySet:  # noqa: B006
    """Write the CA (reused when ``out`` has one), the gateway certificate for ``hosts``, a
    client certificate and a fresh password for each of ``names`` (other identities already in
    the dictionary are kept) into ``out``. Raises KeysError on bad input."""
    if not names:
        raise KeysError("--names: give at least one identity")
    if not 1 <= days <= 36500:
        raise KeysError(f"--days: {days}: must be in [1, 36500]")
    out = out.expanduser().resolve()
    if out.exists() and not out.is_dir():
        raise KeysError(f"--out: {out}: exists and is not a directory")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise KeysError(f"--out: {out}: {err.strerror}") from None
    try:
        return _write_all(out, names, hosts, days)
    except OSError as err:
        raise KeysError(f"{err.filename or out}: {err.strerror}") from None


def _write_all(out: Path, names: list[str], hosts: list[str], days: int) -> KeySet:
    ca_cert, ca_key = _load_or_make_ca(out, days)
    server_cert, server_key, _ = identity_files(SERVER_IDENTITY)
    keys = KeySet(out, out / CA_FILE, out / server_cert, out / server_key, out / DICTIONARY_FILE)
    _issue(ca_cert, ca_key, SERVER_IDENTITY, hosts, days, keys.server_cert, keys.server_key)
    passwords = _read_dictionary(keys.dictionary)
    for name in names:
        cert_file, key_file, password_file = identity_files(name)
        cert, key = out / cert_file, out / key_file
        _issue(ca_cert, ca_key, name, None, days, cert, key)
        keys.clients[name] = (cert, key)
        passwords[name] = secrets.token_urlsafe(18)
        keys.passwords[name] = passwords[name]
        _write(out / password_file, (passwords[name] + "\n").encode(), private=True)
    _write(keys.dictionary, "".join(f"{u}:{p}\n" for u, p in passwords.items()).encode(),
           private=True)
    return keys


def toml_snippet(keys: KeySet, console: str) -> str:
    """The ``[link.security]`` lines for hil.toml (mTLS, the secure default): every process
    finds its own files in ``keys_dir`` by its identity; and which files each host needs."""
    lines = [
        "[link.security]",
        'mode = "mtls"                   # or "tls-password"; endpoint becomes tls/HOST:PORT',
        f'keys_dir = "{keys.out}"        # on each host: the folder with its files (below)',
    ]
    if console != "console":
        lines.append(f'console_identity = "{console}"')
    for host, files in HOST_FILES.items():
        present = [name for name in files if (keys.out / name).is_file()]
        lines.append(f"# {host}: {' '.join(present)}")
    for name in (n for n in keys.clients if n not in RIGHTS):
        cert, key, password = identity_files(name)
        lines.append(f"# {name} (read only): {cert} {key} {password}; connect with --set "
                     f"link.security.connect_cert_file=<dir>/{cert} --set "
                     f"link.security.connect_key_file=<dir>/{key}")
    return "\n".join(lines)
