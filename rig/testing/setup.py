"""The configuration of one test: the rig folder's hil.toml with a bus port and a link endpoint
no other test uses, as ``--set`` items for processes and as a validated dict."""

from __future__ import annotations

import socket
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rig import config, defaults, scenario

LOOPBACK = "127.0.0.1"


def free_port(kind: int = socket.SOCK_STREAM) -> int:
    """A port of the loopback interface that nothing listens on now (TCP or UDP ``kind``)."""
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind((LOOPBACK, 0))
        return int(s.getsockname()[1])


@dataclass
class HilConfig:
    """``path``: the hil.toml used; ``overrides``: ``KEY=VALUE`` items on top of it (the test's
    ports first); ``folder``: the rig folder, where scenario names are looked up first."""

    path: Path
    folder: Path
    overrides: list[str] = field(default_factory=list)

    @classmethod
    def for_folder(cls, folder: Path) -> HilConfig:
        """The folder's hil.toml (else the bundled one) on a free bus port and link endpoint."""
        own = folder / "hil.toml"
        path = own if own.is_file() else defaults.CONFIG
        ports = [f"bus.port={free_port(socket.SOCK_DGRAM)}",
                 f"link.endpoint=tcp/{LOOPBACK}:{free_port()}"]
        return cls(path.resolve(), folder, ports)

    @property
    def cfg(self) -> dict[str, Any]:
        """The validated configuration (rig.config.load)."""
        return config.load(self.path, self.overrides)

    def with_sets(self, *items: str) -> HilConfig:
        """A copy with more ``KEY=VALUE`` overrides."""
        return HilConfig(self.path, self.folder, [*self.overrides, *items])

    def set_args(self) -> list[str]:
        """The overrides as command-line arguments of a ``hil`` process."""
        return [arg for item in self.overrides for arg in ("--set", item)]

    def scenario(self, name_or_path: str | Path, sets: tuple[str, ...] = ()) -> scenario.Scenario:
        """A scenario by path, or by name from the folder's scenarios/ first, then as ``hil``
        finds it (rig.scenario.find); ``sets`` win over its [config], as with ``hil sim``."""
        own = self.folder / "scenarios" / f"{name_or_path}.toml"
        return scenario.load(str(own if own.is_file() else name_or_path)).with_sets(sets)


@dataclass
class RunResult:
    """A finished run: its metrics.json body and its run folder."""

    body: dict[str, Any]
    folder: Path

    @property
    def passed(self) -> bool:
        return bool(self.body.get("passed"))

    @property
    def host_stall_s(self) -> float | None:
        """How far the rig's clock fell behind real time [s], when that was more than the run
        absorbs (rig.runs.metrics.realtime_held); None when it kept real time."""
        realtime = self.body.get("realtime", {})
        return None if realtime.get("held", True) else realtime["tick_lateness_max_s"]

    @property
    def host_stall(self) -> str | None:
        """The host stall in words (rig.runs.metrics.stall_told); None when it kept real time."""
        from rig.runs.metrics import stall_told  # numpy, which the plugin's start does not need

        return stall_told(self.body.get("realtime", {}))

    def failed(self) -> list[dict[str, Any]]:
        """The expectations that did not hold, and the run itself when it was cut short (why,
        and the log of the traceback when an exception cut it: rig.runs.guard)."""
        out = [x for x in self.body.get("expectations", []) if not x["ok"]]
        if self.body.get("cut_short"):
            log = self.body.get("error_log")
            out.append({"metric": "run", "ok": False, "why": "cut short: " + self.body.get(
                "reason", "cut short") + (f"; traceback in {self.folder / log}" if log else "")})
        return out
