"""An external controller under test (``controller.kind = "external"``): a separate process,
not ``hil controller``, that speaks the DBC contract (docs/controller-under-test.md) on the
rig's bus through the Zenoh link (python-can's ``zenoh`` interface): it pairs each tick's ENCODER
and GAUGE by their Tick, answers with a DRIVE_CMD stamped with that tick, sends
HEARTBEAT_CONTROLLER, resets a faulted drive and enables it, and takes the operator's reference
from ``hil/<rig>/ref``. Its control law is tests.controllers.fixed_smith; its set points are
clamped to the drive's envelope and the DBC range (controller.commander.SetPointLimiter), so that
a loop that rings on a stalled host is judged by the rig instead of ending in an encode error.

    python -m tests.controllers.external_node --config hil.toml [--set KEY=VALUE ...]
"""

from __future__ import annotations

import argparse
import signal
import time

import can

from controller.commander import SetPointLimiter
from protocol.frames import DRIVE_STATES, NODE_STATES, FrameChecker, FrameEncoder
from protocol.operator import decode_ref
from protocol.sessions import client_session
from protocol.timing import HEARTBEAT_PERIOD_S, TS_S
from rig import config
from tests.controllers.fixed_smith import FixedSmith

CONNECT_TIMEOUT_S = 60.0


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--config", default=None)
    parser.add_argument("--set", dest="overrides", action="append", default=[])
    args = parser.parse_args()
    cfg = config.load(args.config, args.overrides)
    channel = f"hil/{cfg['rig']['name']}"
    bus = can.Bus(interface="zenoh", channel=channel, endpoint=cfg["link"]["endpoint"],
                  connect_timeout_s=CONNECT_TIMEOUT_S)
    session = client_session(cfg, "external controller", CONNECT_TIMEOUT_S)
    reference: list[float] = []
    session.declare_subscriber(f"{channel}/ref", lambda s: reference.append(
        decode_ref(bytes(s.payload.to_bytes()))))
    running = [True]
    signal.signal(signal.SIGTERM, lambda *_: running.clear())
    try:
        serve(bus, FixedSmith(cfg), reference, running, SetPointLimiter.from_config(cfg, TS_S))
    finally:
        bus.shutdown()
        session.close()
    return 0


def serve(bus: can.BusABC, law: FixedSmith, reference: list[float], running: list[bool],
          limiter: SetPointLimiter) -> None:
    """One step per tick's sensor pair until ``running`` is emptied."""
    encoder, checker = FrameEncoder(), FrameChecker()
    pending: dict[int, dict[str, float]] = {}
    faulted, held, last_beat, t0 = False, None, 0.0, time.monotonic()
    while running:
        now = time.monotonic()
        if now - last_beat >= HEARTBEAT_PERIOD_S:
            last_beat = now
            bus.send(encoder.encode("HEARTBEAT_CONTROLLER", NodeState=NODE_STATES["RUNNING"],
                                    UptimeMs=round((now - t0) * 1000)))
        frame = bus.recv(TS_S)
        checked = checker.check(frame) if frame is not None else None
        if checked is None or not checked.accepted:
            continue
        sig = checked.signals
        if checked.name == "DRIVE_STATUS":
            faulted = int(sig["State"]) == DRIVE_STATES["FAULT"]
        elif checked.name in ("ENCODER", "GAUGE"):
            tick = int(sig["Tick"])
            sample = pending.setdefault(tick, {})
            sample[checked.name] = sig["ThetaM" if checked.name == "ENCODER" else "GaugeTorque"]
            if len(sample) < 2:
                continue
            del pending[tick]
            for old in [k for k in pending if (tick - k) % 65536 < 32768]:
                del pending[old]
            if held is None:
                held = sample["ENCODER"]  # no reference yet: hold the arm where it is
            r = reference[-1] if reference else held
            u = limiter.limit(tick, law.step(r, sample["ENCODER"], sample["GAUGE"]))
            bus.send(encoder.encode("DRIVE_CMD", ThetaMRef=u, Enable=int(not faulted),
                                    FaultReset=int(faulted), SyncTick=tick))


if __name__ == "__main__":
    raise SystemExit(main())
