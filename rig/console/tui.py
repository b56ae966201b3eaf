"""Interactive terminal view of ``hil console`` (rich): live values and keys to drive the rig.

Keys: ↑/↓ or k/j move the tip reference by STEP_RAD, 0 returns it to 0, p toggles the payload
between the nominal and the heavy one, d jumps the forward delay by DELAY_STEP_S, g toggles a
gauge drift, c cuts the link for CUT_S, q quits. Processes appearing or disappearing are shown.
"""

from __future__ import annotations

import os
import select
import sys
import termios
import tty
from collections.abc import Callable
from pathlib import Path
from typing import Any

from rich.console import Console as RichConsole
from rich.console import Group
from rich.live import Live
from rich.table import Table

from protocol.errors import InputError
from protocol.frames import choice_names
from rig.console.engine import Console

DRIVE_STATES = choice_names("DRIVE_STATUS", "State")
STEP_RAD = 0.1
DELAY_STEP_S = 0.1
CUT_S = 0.3
HEAVY_PAYLOAD_KG = 0.08
DRIFT_NM_PER_S = 0.01
KEYS = "↑/k +0.1 rad  ↓/j −0.1 rad  0 zero  p payload  d delay +0.1 s  g drift  c cut  q quit"
TELEMETRY_ROWS = (("tip estimate", "tip_estimate_rad", "rad"), ("ω̂", "omega_hat", "rad/s"),
                  ("k̂", "k_hat", "N·m/rad"), ("τ̂ (round trip)", "tau_hat", "s"),
                  ("μ̂", "mu_hat", "s"), ("Kd", "kd", ""), ("α", "alpha", ""),
                  ("ω sentinel S/|Z|", "omega_ratio", ""), ("τ sentinel S/|Z|", "tau_ratio", ""),
                  ("ω locked", "omega_locked", ""), ("τ locked", "tau_locked", ""),
                  ("identifying", "identifying", ""), ("drive state", "drive_state", ""),
                  ("sensors stale", "stale", ""), ("controller steps", "steps", ""))


class Operator:
    """What the keys change: reference, payload, delay, drift (nominal values from hil.toml)."""

    def __init__(self, console: Console, cfg: dict[str, Any]) -> None:
        self.console = console
        self.nominal_payload = cfg["plant"]["payload_kg"]
        self.payload = self.nominal_payload
        self.delay = cfg["link"]["forward_delay_s"]
        self.drift = 0.0
        sm = cfg["smith"]
        self.nominal = {"omega_hat": sm["omega0_rad_s"], "tau_hat": sm["tau0_s"],
                        "k_hat": sm["k0_nm_per_rad"], "mu_hat": sm["mu0_s"]}
        self.quit = False

    def key(self, k: str) -> None:
        c = self.console
        if k in ("\x1b[A", "k"):
            c.set_reference(c.state.r_rad + STEP_RAD)
        elif k in ("\x1b[B", "j"):
            c.set_reference(c.state.r_rad - STEP_RAD)
        elif k == "0":
            c.set_reference(0.0)
        elif k == "p":
            heavy = self.payload == self.nominal_payload
            self.payload = HEAVY_PAYLOAD_KG if heavy else self.nominal_payload
            c.fault("payload", self.payload)
        elif k == "d":
            self.delay = round(self.delay + DELAY_STEP_S, 3)
            c.fault("delay", self.delay)
        elif k == "g":
            self.drift = 0.0 if self.drift else DRIFT_NM_PER_S
            c.fault("gauge-drift", self.drift)
        elif k == "c":
            c.fault("link-cut", CUT_S)
        elif k == "q":
            self.quit = True


def screen(op: Operator) -> Group:
    st = op.console.state
    tel = st.telemetry.get("controller", {})
    head = Table.grid(padding=(0, 2))
    head.add_row(f"tip reference r = {st.r_rad:+.3f} rad", f"payload {op.payload:g} kg",
                 f"forward delay {op.delay:g} s", f"gauge drift {op.drift:g} N·m/s")
    values = Table(title="controller telemetry", expand=False)
    for col in ("", "value", "nominal"):
        values.add_column(col, justify="right")
    for label, key, unit in TELEMETRY_ROWS:
        v = tel.get(key)
        if key == "drive_state" and v is not None:
            v = DRIVE_STATES.get(int(v), str(v))
        shown = "—" if v is None else (f"{v:.5g} {unit}" if isinstance(v, float) else str(v))
        nominal = op.nominal.get(key)
        values.add_row(label, shown, "" if nominal is None else f"{nominal:g}")
    procs = Table(title="processes")
    procs.add_column("process")
    procs.add_column("state")
    for name, up in sorted(st.alive.items()):
        procs.add_row(name, "[green]alive[/]" if up else "[red]gone[/]")
    log = Table(title="log", expand=False)
    log.add_column("event", max_width=70)
    for entry in st.log[-6:]:
        log.add_row(_describe(entry))
    body = Table.grid(padding=(0, 2))
    body.add_row(values, Group(procs, log))
    return Group(head, body, KEYS)


def _describe(entry: dict[str, Any]) -> str:
    kind = entry["kind"]
    if kind == "fault":
        return entry.get("text") or f"fault {entry['fault']}: {entry.get('error')}"
    if kind in ("alive", "gone"):
        return f"{entry['process']} {'appeared' if kind == 'alive' else 'disappeared'}"
    return kind


def _read_keys(fd: int, timeout_s: float) -> list[str]:
    ready, _, _ = select.select([fd], [], [], timeout_s)
    if not ready:
        return []
    data = os.read(fd, 64).decode(errors="ignore")
    keys, i = [], 0
    while i < len(data):
        if data.startswith("\x1b[", i) and i + 2 < len(data):
            keys.append(data[i:i + 3])
            i += 3
        else:
            keys.append(data[i])
            i += 1
    return keys


def run_tui(console: Console, cfg: dict[str, Any], stop: Callable[[], bool],
            capture: str | None = None) -> None:
    """Live view until q or ``stop()``; ``capture`` gets the last screen as text."""
    if not sys.stdin.isatty():
        raise InputError("console: no terminal; use --script SCENARIO to run headless")
    op = Operator(console, cfg)
    fd = sys.stdin.fileno()
    saved = termios.tcgetattr(fd)
    out = RichConsole()
    try:
        tty.setcbreak(fd)
        with Live(screen(op), console=out, refresh_per_second=10, screen=False) as live:
            while not (op.quit or stop()):
                for k in _read_keys(fd, 0.1):
                    op.key(k)
                live.update(screen(op))
    finally:
        termios.tcsetattr(fd, termios.TCSADRAIN, saved)
    if capture:
        text = RichConsole(record=True, width=160, file=open(os.devnull, "w"))  # noqa: SIM115
        text.print(screen(op))
        Path(capture).write_text(text.export_text())
