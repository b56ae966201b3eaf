"""``hil bench``: benchmarks that print figures (no pass/fail)."""

from __future__ import annotations

import argparse
from typing import Any


def register(subparsers: Any, common: argparse.ArgumentParser) -> None:
    p = subparsers.add_parser("bench", parents=[common], help="benchmarks (print figures)")
    p.add_argument("what", choices=["clock"], help="clock: rig clock lateness vs send_periodic")
    p.add_argument("--duration", type=float, default=60.0, metavar="S")
    p.add_argument("--work-us", type=float, default=300.0, metavar="US",
                   help="computation of the controller-like load per tick (µs)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from rig.bench.clock import run_clock_bench

    return run_clock_bench(args)
