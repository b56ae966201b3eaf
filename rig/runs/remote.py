"""``hil run SCENARIO --rig ENDPOINT``: a scenario played from the console host against a rig that
``hil rig`` serves elsewhere (DESIGN §2, §5).

Only the console-site processes start here: the controller (unless ``controller.kind =
"external"``) and the scripted console. The run waits for the rig (``alive/rig``) and checks that
it runs the scenario's configuration; at the scenario's start it takes the emulator's and the
gateway's live summaries (protocol.live), which give the rig tick at the console's t = 0; at the
end it fetches the rig's records of the run: the ground truth and the bus log over the run's
ticks, and the summaries since the start. The run folder then holds what a one-host run's holds
and is evaluated the same way, on rig time.
"""

from __future__ import annotations

import math
import time
import tomllib
from typing import Any

from protocol.errors import LinkError
from protocol.faults import EMULATOR, GATEWAY, KINDS
from protocol.link import RESET, FaultCommand
from protocol.live import fetch_live, tick_at_wall
from protocol.sessions import client_session
from protocol.timing import TS_S
from rig.console.faults import send_fault
from rig.records import jsondoc
from rig.records.serve import fetch
from rig.records.tickcsv import FLUSH_EVERY
from rig.runs.orchestrator import START_TIMEOUT_S, Orchestrator
from rig.runs.service import CONFIG_RECORD

RIG_SITE = {section: None for section in ("plant", "motor", "drive", "encoder", "gauge")}
RIG_SITE["link"] = ("forward_delay_s", "return_delay_s", "jitter_s", "loss", "seed",
                    "release_from", "stamp_max_age_s", "playout_lead_s")
"""The configuration the rig site runs with (None: the whole section): a remote run's must match."""
RESTORED = [kind for kind in KINDS.values() if kind.config_key and kind.owner == GATEWAY]
"""The link faults that change a configured value: a remote run sets each back to its
configuration first, as the reset does the emulator's (the rig keeps what an earlier run left)."""
LIVE_PROCESSES = ("emulator", "gateway")
MARGIN_TICKS = 50  # fetched around the run's ticks, as a one-host run's records have them


def rig_site_differences(run_cfg: dict[str, Any], rig_cfg: dict[str, Any]) -> list[str]:
    """``KEY: rig value, run value`` for each rig-site key where the two configurations differ."""
    out = []
    for section, keys in RIG_SITE.items():
        ours, theirs = run_cfg.get(section, {}), rig_cfg.get(section, {})
        for key in keys or sorted(set(ours) | set(theirs)):
            if ours.get(key) != theirs.get(key):
                out.append(f"{section}.{key} = {theirs.get(key)!r} on the rig, "
                           f"{ours.get(key)!r} in this run")
    return out


class RemoteRun(Orchestrator):
    """Runs one scenario's console site against a remote ``hil rig``."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._marks: dict[str, dict[str, Any]] = {}
        self.endpoint = self.cfg["link"]["endpoint"]

    def _start_rig(self) -> None:
        """Nothing to start: ``hil rig`` runs the rig's processes on its host."""

    def _connect(self) -> Any:
        """A session to the rig's gateway, tried once: the rig is up already, and what keeps a
        console host from it (an address, a certificate) does not mend itself."""
        try:
            return client_session(self.cfg, self.who, self.cfg["link"]["connect_timeout_s"],
                                  self.role)
        except LinkError as err:
            self.stop(f"{err}: is `hil rig` running there?" if "Connection refused" in str(err)
                      else str(err))
            return None

    def _rig_up(self, session: Any) -> bool:
        return self._await("rig", session, missing=f"no rig {self.keys.channel} answers at "
                           f"{self.endpoint} within {START_TIMEOUT_S:g} s: start `hil rig` on "
                           "its host")

    def _rig_is_up(self, session: Any) -> None:
        """Checked, reset, then the controller and the scenario as on one host."""
        if self._same_config(session) and self._restore(session):
            super()._rig_is_up(session)

    def _same_config(self, session: Any) -> bool:
        """The rig runs this run's rig-site configuration (else the run stops, saying how)."""
        try:
            rig_cfg = tomllib.loads(fetch(session, self.keys, CONFIG_RECORD).decode())
        except (LinkError, tomllib.TOMLDecodeError) as err:
            self.stop(f"cannot read the rig's configuration: {err}")
            return False
        differ = rig_site_differences(self.cfg, rig_cfg)
        if differ:
            name = self.scenario.name if self.scenario else "SCENARIO"
            self.stop(f"the rig runs another configuration than this run ({'; '.join(differ)})"
                      f": start it with `hil rig --scenario {name}` (and the same --set)")
        return not differ

    def _restore(self, session: Any) -> bool:
        """Put the emulated rig back as at power-on (the arm at rest at 0, the configured plant
        and sensors) and the link's faultable values back to this run's configuration: a rig
        keeps what an earlier run left (False: the rig did not acknowledge, the run stopped)."""
        timeout_s = self.cfg["link"]["ack_timeout_s"]
        try:
            send_fault(session, self.keys, FaultCommand(RESET, 0.0), timeout_s,
                       key=self.keys.reset, target=EMULATOR)
        except LinkError as err:
            self.stop(f"the rig could not be reset: {err}")
            return False
        said = ["the emulator as at power-on"]
        for kind in RESTORED:
            section, key = kind.config_key.split(".")
            value = float(self.cfg[section][key])
            try:
                ack = send_fault(session, self.keys, FaultCommand(kind.name, value), timeout_s)
            except LinkError as err:
                self.stop(f"the rig's state could not be set to this run's configuration: {err}")
                return False
            if ack.error:
                self.stop(f"the rig refused fault {kind.name} {value:g}: {ack.error}")
                return False
            said.append(f"{kind.name} {value:g}")
        self.tell(f"hil run: the rig set to this run's configuration ({', '.join(said)})")
        return True

    def _controller_up(self, session: Any) -> bool:
        if self.cfg["controller"]["kind"] != "external":
            return super()._controller_up(session)
        self.tell("hil run: controller.kind = external: not started here and not waited for "
                  "(its heartbeat is on the rig's bus)")
        return True

    def _started(self, session: Any, t0: float) -> None:
        try:
            for name in LIVE_PROCESSES:
                self._marks[name] = fetch_live(session, self.keys, name)
        except LinkError as err:
            self.stop(f"the rig's summaries at the start: {err}")
            return
        self.state.t0_tick = tick_at_wall(self._marks["emulator"], t0, TS_S)

    def _failed(self, ended_ok: tuple[str, ...] = ()) -> bool:
        if super()._failed(ended_ok):
            return True
        put, gone = self._seen.get("rig", (0.0, 0.0))
        if 0.0 < put < gone:
            self._cut(f"the rig stopped answering at {self.endpoint} (its liveliness token "
                      f"{self.keys.alive('rig')} is gone)")
            self.tell(f"hil run: {self.state.reason}")
            self._stop.set()
            return True
        return False

    def _ended(self, session: Any) -> None:
        """The rig's records of the run into the run folder (what there is, when cut short)."""
        if self.state.t0_tick is None or len(self._marks) < len(LIVE_PROCESSES):
            return
        assert self.scenario is not None
        low = math.floor(self.state.t0_tick) - MARGIN_TICKS
        high = math.ceil(self.state.t0_tick + self.scenario.duration_s / TS_S) + MARGIN_TICKS
        self.tell(f"hil run: fetching the rig's records of ticks {low}..{high}")
        try:
            summaries = {name: fetch_live(session, self.keys, name, self._marks[name])
                         for name in LIVE_PROCESSES}
            behind = high + FLUSH_EVERY - int(summaries["emulator"]["tick"])
            if behind > 0:  # the ground truth of the last ticks is written by now
                time.sleep(behind * TS_S)
            for name, body in summaries.items():
                jsondoc.write(self.folder / f"{name}.json", body)
            (self.folder / "truth.csv").write_bytes(
                fetch(session, self.keys, "truth.csv", low, high))
            assert self.state.bus_log is not None
            self.state.bus_log.write_bytes(fetch(session, self.keys, "bus.log", low, high))
        except LinkError as err:
            self._cut(f"the rig's records could not be fetched: {err}")
            self.tell(f"hil run: {self.state.reason}")
