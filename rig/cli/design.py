"""``hil design``: alpha and Kd by eq. 32, margins on the discretised loop, damping, Nyquist."""

from __future__ import annotations

import argparse
import json
from typing import Any

from protocol.timing import TS_S
from rig import config


def register(subparsers: Any, common: argparse.ArgumentParser) -> None:
    p = subparsers.add_parser("design", parents=[common],
                              help="tune R(s) = Kd s^alpha (eq. 32) and check the loop")
    p.add_argument("--phase-margin", type=float, default=None, metavar="DEG",
                   help="phase margin (default tuning.phase_margin_deg)")
    p.add_argument("--crossover", type=float, default=None, metavar="RAD_S",
                   help="gain crossover (default from tuning.rule)")
    p.add_argument("--omega", type=float, default=None, metavar="RAD_S",
                   help="link frequency (default smith.omega0_rad_s)")
    p.add_argument("--with-motor", action="store_true", help="include M(s) in the loop checked")
    p.add_argument("--nyquist", default=None, metavar="PNG", help="draw Fig. 8 to this file")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from controller.fractional import FractionalSettings  # here: every hil process imports this
    from controller.tuning import TuningRule, design

    cfg = config.load(args.config, args.overrides)
    omega = cfg["smith"]["omega0_rad_s"] if args.omega is None else args.omega
    rule = TuningRule.from_config(cfg)
    pm = rule.phase_margin_deg if args.phase_margin is None else args.phase_margin
    wc = rule.crossover(omega) if args.crossover is None else args.crossover
    mu = cfg["smith"]["mu0_s"] if args.with_motor else None
    d = design(pm, wc, omega, TS_S, FractionalSettings.from_config(cfg), mu)
    if args.nyquist:
        from controller.design_plot import plot_nyquist

        plot_nyquist(d, args.nyquist)
    if args.json:
        print(json.dumps({"alpha": d.alpha, "kd": d.kd, "phase_margin_deg": d.phase_margin_deg,
                          "crossover_rad_s": d.crossover_rad_s, "damping": d.damping}))
    else:
        _print_table(d, pm, wc)
    return 0


def _print_table(d: Any, pm: float, wc: float) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"R(s) = Kd·s^α for φm = {pm:g}°, ωc = {wc:.4g} rad/s, "
                        f"ω = {d.omega_rad_s:.4g} rad/s (Ts = {d.ts_s * 1e3:g} ms)")
    table.add_column("figure")
    table.add_column("value", justify="right")
    table.add_row("α", f"{d.alpha:.4f}")
    table.add_row("Kd", f"{d.kd:.5g}")
    table.add_row("phase margin (discretised loop)", f"{d.phase_margin_deg:.2f}°")
    table.add_row("crossover", f"{d.crossover_rad_s:.3f} rad/s")
    for c in d.crossings:
        table.add_row("  |L| = 1 at", f"{c.omega_rad_s:.3f} rad/s, ∠L = {c.phase_deg:.1f}°")
    table.add_row("least-damped closed-loop pole", f"{d.pole.real:.3f} ± {abs(d.pole.imag):.3f}j")
    table.add_row("damping ζ", f"{d.damping:.3f}")
    Console().print(table)
