"""``hil rig``: the rig site as one long-running service (DESIGN §2, §6).

It starts the gateway and the emulator as ``hil run`` does and supervises them the same way (a
process that dies or stops answering ends the service, named with its exit status and the last
lines of its log). Once both are up it announces itself (liveliness ``hil/<rig>/alive/rig``, as
the ``rig`` identity) and serves its records: the folder's files by rig-time window
(rig.records.serve) and, from the processes themselves, their live summaries (protocol.live).
A console host plays scenarios against it with ``hil run SCENARIO --rig ENDPOINT``.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import tomli_w

from rig.records.serve import RecordServer
from rig.runs.folder import without_secrets
from rig.runs.orchestrator import Orchestrator, RunState
from rig.scenario import Scenario

WATCH_S = 0.25
CONFIG_RECORD = "config.toml"
"""The rig's effective configuration in its records: a console host checks its run against it."""


class RigService(Orchestrator):
    """The gateway and the emulator, kept running and watched until ``stop()``."""

    role = "rig"

    def __init__(self, cfg: dict[str, Any], folder: Path, config_path: str,
                 overrides: list[str], scenario: Scenario | None = None,
                 tell: Callable[[str], None] | None = None) -> None:
        """``scenario``: the one whose [config] the rig runs with (None: the configuration
        alone); records go to ``folder``."""
        super().__init__(cfg, scenario, folder, config_path, overrides, tell=tell)
        self.who = "hil rig"
        self.serving = False

    def run(self) -> RunState:
        (self.folder / CONFIG_RECORD).write_text(tomli_w.dumps(without_secrets(self.cfg)))
        session = watch = server = token = None
        try:
            self._start_rig()
            session = self._connect()
            if session is not None:
                watch = session.liveliness().declare_subscriber(
                    self.keys.alive("*"), self._on_alive, history=True)
                if self._await("gateway", session) and self._await("emulator", session):
                    server = RecordServer(session, self.keys, self.folder).start()
                    token = session.liveliness().declare_token(self.keys.alive("rig"))
                    self._serve()
        finally:
            self.serving = False
            for entity in (token, watch):
                if entity is not None:
                    entity.undeclare()
            if server is not None:
                server.close()
            self._stop_all()
            if session is not None:
                session.close()
        return self.state

    def _serve(self) -> None:
        self.serving = True
        endpoint = self.cfg["link"]["endpoint"]
        self.tell(f"hil rig: {self.keys.channel} serving on {endpoint}, records in "
                  f"{self.folder}; `hil run SCENARIO --rig {endpoint}` plays from a console "
                  "host; Ctrl-C stops")
        while not (self._stop.wait(WATCH_S) or self._failed()):
            pass
