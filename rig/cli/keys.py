"""``hil keys``: a local CA and certificates (and a password dictionary) for a secured link."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from rig.security.keys import (
    DEFAULT_HOSTS,
    DEFAULT_NAMES,
    generate,
    parse_hosts,
    parse_names,
    toml_snippet,
)


def register(subparsers: Any, common: argparse.ArgumentParser) -> None:
    p = subparsers.add_parser(
        "keys", help="generate a local CA, gateway and client certificates for a test setup",
        description="Writes ca.pem, gateway.pem, NAME.pem per identity (keys *-key.pem and "
                    "NAME.password, mode 0600) and passwords.txt into --out, then prints the "
                    "[link.security] lines for hil.toml and which files each host needs. Each "
                    "process connects as its role's identity (console, controller, rig; others "
                    "read only). An existing CA in --out is reused.")
    p.add_argument("--out", default="keys", metavar="DIR", help="output folder (default ./keys)")
    p.add_argument("--names", default=",".join(DEFAULT_NAMES), metavar="A,B,...",
                   help=f"client identities (default {','.join(DEFAULT_NAMES)})")
    p.add_argument("--hosts", default=",".join(DEFAULT_HOSTS), metavar="H,...",
                   help="names and addresses the gateway is reached at (certificate SAN; "
                        f"default {','.join(DEFAULT_HOSTS)})")
    p.add_argument("--days", type=int, default=365, help="validity in days (default 365)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    names = parse_names(args.names)
    keys = generate(Path(args.out), names, parse_hosts(args.hosts), args.days)
    console = "console" if "console" in names else names[0]
    print(f"# wrote {keys.out}: CA, gateway certificate for {args.hosts}, "
          f"identities {', '.join(names)}; put in hil.toml (mode mtls or tls-password):")
    print(toml_snippet(keys, console))
    return 0
