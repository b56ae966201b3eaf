"""``hil bench``: benchmarks that print figures (no pass/fail)."""

from __future__ import annotations

import argparse
from typing import Any

from protocol.errors import InputError


def register(subparsers: Any, common: argparse.ArgumentParser) -> None:
    p = subparsers.add_parser("bench", parents=[common], help="benchmarks (print figures)")
    p.add_argument("what", choices=["clock", "flood"],
                   help="clock: rig clock lateness vs send_periodic; flood: the emulator under "
                        "fuzzed frames")
    p.add_argument("--duration", type=float, default=60.0, metavar="S", help="clock: how long")
    p.add_argument("--work-us", type=float, default=300.0, metavar="US",
                   help="clock: computation of the controller-like load per tick (µs)")
    p.add_argument("--frames", type=int, default=100_000, help="flood: fuzzed frames to send")
    p.add_argument("--rate", type=float, default=5000.0, metavar="HZ",
                   help="flood: fuzzed frames per second")
    p.add_argument("--valid-share", type=float, default=0.02, metavar="X",
                   help="flood: share of DRIVE_CMDs with valid E2E and a random set point")
    p.add_argument("--seed", type=int, default=0, help="flood: the fuzzer's seed")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.what == "clock":
        from rig.bench.clock import run_clock_bench

        _check("--duration", args.duration, 1.0, 3600.0)
        return run_clock_bench(args)
    from rig.bench.flood import run_flood_bench

    _check("--frames", args.frames, 1, 10_000_000)
    _check("--rate", args.rate, 1.0, 100_000.0)
    _check("--valid-share", args.valid_share, 0.0, 1.0)
    return run_flood_bench(args)


def _check(flag: str, value: float, low: float, high: float) -> None:
    if not low <= value <= high:
        raise InputError(f"{flag} = {value}: must be in [{low:g}, {high:g}]")
