"""The user documentation that is generated from the code (DESIGN §5-6, issue #12 point 9), so it
cannot drift: ``docs/scenarios.md`` whole (rig.docs.scenarios), and the blocks between
``<!-- BEGIN GENERATED name -->`` and ``<!-- END GENERATED name -->`` of
``docs/controller-under-test.md`` (rig.docs.contract), whose prose is written by hand.

``python -m rig.docs`` rewrites them; ``python -m rig.docs --check`` writes nothing and exits 1
when a file differs from what it would write (tests/rig/test_docs.py checks the same).

May import everything of flexhil (it documents it); nothing imports it.
"""

from __future__ import annotations

import argparse
import re
import sys
from collections.abc import Callable
from pathlib import Path

DOCS = Path(__file__).resolve().parents[2] / "docs"
"""The checkout's docs/ folder."""
BLOCK = re.compile(r"(<!-- BEGIN GENERATED (?P<name>[a-z0-9-]+) -->\n)(?P<body>.*?)"
                   r"(<!-- END GENERATED (?P=name) -->)", re.S)


def fill(text: str, blocks: dict[str, str], source: str) -> str:
    """``text`` with the body of each generated block replaced by ``blocks[name]``; ValueError
    when a block of ``text`` is unknown, or one of ``blocks`` is missing from ``text``."""
    found = [m.group("name") for m in BLOCK.finditer(text)]
    unknown, missing = set(found) - set(blocks), set(blocks) - set(found)
    if unknown or missing:
        raise ValueError(f"{source}: generated blocks unknown {sorted(unknown)}, "
                         f"missing {sorted(missing)} (known: {', '.join(blocks)})")
    return BLOCK.sub(lambda m: f"{m.group(1)}{blocks[m.group('name')]}\n{m.group(4)}", text)


def documents(folder: Path = DOCS) -> dict[Path, Callable[[], str]]:
    """Each generated document's path and how to make its text as the code stands now."""
    from rig.docs import contract, scenarios

    cut = folder / "controller-under-test.md"
    return {folder / "scenarios.md": scenarios.render,
            cut: lambda: fill(cut.read_text(), contract.blocks(), cut.name)}


def stale(folder: Path = DOCS) -> list[Path]:
    """The documents whose text differs from what the generator writes now."""
    return [path for path, make in documents(folder).items()
            if not path.is_file() or path.read_text() != make()]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m rig.docs",
                                description="write the documentation generated from the code")
    p.add_argument("--check", action="store_true",
                   help="write nothing; exit 1 when a document is out of date")
    p.add_argument("--docs", type=Path, default=DOCS, metavar="DIR",
                   help=f"the docs folder (default {DOCS})")
    args = p.parse_args(argv)
    try:
        if args.check:
            old = stale(args.docs)
            for path in old:
                print(f"out of date: {path} (run python -m rig.docs)", file=sys.stderr)
            return 1 if old else 0
        texts = {path: make() for path, make in documents(args.docs).items()}  # all, or none
        for path, text in texts.items():
            if not path.is_file() or path.read_text() != text:
                path.write_text(text)
                print(f"wrote {path}")
    except (OSError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0
