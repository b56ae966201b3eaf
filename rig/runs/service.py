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
    plays = False

    def __init__(self, cfg: dict[str, Any], folder: Path, config_path: str,
                 overrides: list[str], scenario: Scenario | None = None,
                 tell: Callable[[str], None] | None = None) -> None:
        """``scenario``: the one whose [config] the rig runs with (None: the configuration
        alone); records go to ``folder``."""
        super().__init__(cfg, scenario, folder, config_path, overrides, tell=tell)
        self.who = "hil rig"

    def run(self) -> RunState:
        (self.folder / CONFIG_RECORD).write_text(tomli_w.dumps(without_secrets(self.cfg)))
        return super().run()

    def _rig_is_up(self, session: Any) -> None:
        """Announce the rig and serve its records until stopped or one of its processes fails."""
        server = RecordServer(session, self.keys, self.folder).start()
        token = session.liveliness().declare_token(self.keys.alive("rig"))
        try:
            self._serve()
        finally:
            token.undeclare()
            server.close()

    def _serve(self) -> None:
        endpoint = self.cfg["link"]["endpoint"]
        self.tell(f"hil rig: {self.keys.channel} serving on {endpoint}, records in "
                  f"{self.folder}; `hil run SCENARIO --rig {endpoint}` plays from a console "
                  "host; Ctrl-C stops")
        while not (self._stop.wait(WATCH_S) or self._failed()):
            pass
