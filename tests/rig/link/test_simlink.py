"""The link as SIL runs it (rig.link.simlink) on plain numbers, and beside the gateway's own down-
and up-link (rig.link.gateway on a virtual bus): the same frames lost, the same set points due at
the same ticks, for the same seed."""

from __future__ import annotations

import math
import time

import can
import numpy as np
import pytest

from protocol.frames import TICK_STAMP_MODULO, FrameEncoder, Layout, message
from protocol.timing import TS_S as TS
from rig import config
from rig.link.simlink import SimLink
from tests.conftest import REPO

LINK = config.load(REPO / "hil.toml")["link"]  # forward 0.46 s, return 0, no jitter or loss


def run(link: SimLink, ticks: int, faults: dict[int, tuple[str, float]] | None = None
        ) -> tuple[list[tuple[int, int]], list[tuple[int, int, float]]]:
    """``ticks`` of the link with ``faults`` at their ticks: (tick arrived, tick of the
    sensors) and, each answered at once, (tick reaching the drive, its due tick, set point = the
    tick it answers)."""
    arrived, released = [], []
    for k in range(ticks):
        if faults and k in faults:
            link.apply(*faults[k], k)
        link.up(k, 0.0, 0.0)
        for tick, _, _ in link.arrived(k):
            arrived.append((k, tick))
            link.send(tick, float(tick))
        released += [(k, due, u) for due, u in link.released(k)]
    return arrived, released


def test_a_clean_link_has_the_round_trip_of_the_bus() -> None:
    """Sensors arrive after the return delay; a set point answering tick s is due at the first
    tick after s + return + forward delay (+ RELEASE_AFTER_DEADLINE_S), playout_lead_s early."""
    link = SimLink({**LINK, "return_delay_s": 0.01})
    arrived, released = run(link, 600)
    assert all(k - tick == 5 for k, tick in arrived) and len(arrived) == 595
    assert {due - round(u) for _, due, u in released} == {5 + 230 + 1}
    lead = round(LINK["playout_lead_s"] / TS)
    assert {due - k for k, due, _ in released} == {lead}
    assert link.nominal_round_trip_s == pytest.approx(0.472)


def test_jitter_keeps_order_and_loss_loses_its_share() -> None:
    """Sensors and set points come in the order they were sent; a set point is never due
    before the one sent before it, unless its SYNC was lost on the way up: then it is timed
    from the return delay (as the gateway does), which is shorter than the hold before it."""
    jitter, loss, n = 0.01, 0.1, 20_000
    link = SimLink({**LINK, "jitter_s": jitter, "loss": loss})
    arrived, released = run(link, n)
    ticks = [tick for _, tick in arrived]
    assert ticks == sorted(ticks), "sensors come in the order they were sent"
    assert all(0 <= k - tick <= jitter / TS + 1 for k, tick in arrived)
    answered = [round(u) for _, _, u in released]
    assert answered == sorted(answered)
    early = [round(u) for (_, due, u), (_, before, _) in zip(released[1:], released, strict=False)
             if due < before]
    assert early and all(math.isnan(link.holds.held_s(s, math.nan)) for s in early)
    pairs = (1 - loss) ** 2 * n  # a tick's sensors need both its ENCODER and its GAUGE
    assert abs(len(arrived) - pairs) <= 4 * math.sqrt(n * (1 - loss) ** 2 * (1 - (1 - loss) ** 2))
    assert len(released) / len(arrived) == pytest.approx(1 - loss, abs=0.01)
    trip = np.array([due - u for _, due, u in released]) * TS
    assert 0.462 < trip.mean() < 0.462 + 2 * jitter  # each direction adds at most its jitter
    summary = link.summary()
    assert summary["round_trip_p50_s"] == pytest.approx(np.median(trip))
    assert summary["forward_lost"] == link.forward.dropped > 0


def test_a_cut_loses_both_directions_for_its_length_and_a_delay_jump_applies_to_what_follows(
        ) -> None:
    link = SimLink(LINK)
    arrived, released = run(link, 2000, {1000: ("link-cut", 0.3), 1300: ("delay", 0.56)})
    got = {tick for _, tick in arrived}
    assert not got & set(range(1000, 1150)) and {999, 1150} <= got
    trips = {round(u): due - round(u) for _, due, u in released}
    assert trips[999] == trips[1150] == 231 and not set(trips) & set(range(1000, 1150))
    assert trips[1299] == 231 and trips[1300] == 281
    with pytest.raises(ValueError, match="link-cut"):
        link.apply("link-cut", -1.0, 2000)


# -- the same draws as the gateway ------------------------------------------------------------

def gateway(*sets: str):
    from rig.link.gateway import Gateway

    cfg = config.load(REPO / "hil.toml", list(sets))
    bus = can.Bus(interface="virtual", channel="simlink-unit", receive_own_messages=False)
    return Gateway(cfg, bus, session=None), bus, cfg["link"]


def tick_of(frame: can.Message) -> int:
    return int(Layout.of(frame.arbitration_id).decode(bytes(frame.data))["Tick"])


def test_sil_loses_the_rig_bus_frames_the_gateway_loses() -> None:
    """Each tick's SYNC, ENCODER and GAUGE heard by a gateway with 30 % loss from rig tick 65400
    on (the 16-bit stamps wrap), and the same ticks in SIL started there (``sil.first_tick``):
    the same SYNCs and the same sensor pairs get through."""
    gw, bus, link_cfg = gateway("link.loss=0.3")
    enc, n, first = FrameEncoder(), 300, 65_400
    try:
        for k in range(n):
            low = (first + k) % TICK_STAMP_MODULO
            for name, signals in (("SYNC", {"Tick": first + k}),
                                  ("ENCODER", {"ThetaM": 0.0, "Tick": low}),
                                  ("GAUGE", {"GaugeTorque": 0.0, "Tick": low})):
                frame = enc.encode(name, **signals)
                frame.timestamp = time.time()
                gw.rig_bus.on_message_received(frame)
        kept = [(f.arbitration_id, (tick_of(f) - first) % TICK_STAMP_MODULO)
                for f in gw.back.pop_due(math.inf)]
    finally:
        bus.shutdown()
    sim = SimLink(link_cfg, first_tick=first)
    for k in range(n):
        sim.up(k, 0.0, 0.0)
    ids = {name: message(name).frame_id for name in ("SYNC", "ENCODER", "GAUGE")}
    both = sorted({t for i, t in kept if i == ids["ENCODER"]}
                  & {t for i, t in kept if i == ids["GAUGE"]})
    assert [tick for tick, _, _ in sim.back.pop_due(math.inf)] == both
    lost_syncs = {k for k in range(n) if (ids["SYNC"], k) not in kept}
    assert {k for k in range(n) if math.isnan(sim.holds.held_s(k, math.nan))} == lost_syncs
    assert 0.15 * n < len(lost_syncs) < 0.45 * n


def test_sil_makes_set_points_due_at_the_ticks_the_gateway_restamps() -> None:
    """DRIVE_CMDs answering ticks 50-449, their SYNCs held 0-8 ms on the way up, each reaching a
    gateway 3 ms after its tick (jitter 10 ms, loss 20 %, a controller heartbeat every 100 ms),
    and the same set points in SIL: the same ones lost, the rest due at the same ticks."""
    gw, bus, link_cfg = gateway("link.jitter_s=0.01", "link.loss=0.2")
    enc, phase = FrameEncoder(), 20.0
    sim = SimLink(link_cfg)
    try:
        for tick in range(500):
            gw.rig_clock.heard(tick, phase + tick * TS)
            gw.uplink.holds.record(tick, 0.004 * (tick % 3))
            sim.holds.record(tick, 0.004 * (tick % 3))
        for s in range(50, 450):
            now = phase + s * TS + 0.004 * (s % 3) + 0.003  # after its sensors
            gw.downlink.push([enc.encode("DRIVE_CMD", ThetaMRef=0.0, SyncTick=s)], now)
            if s % 50 == 0:
                gw.downlink.push([enc.encode("HEARTBEAT_CONTROLLER", NodeState=1)], now)
            sim.send(s, float(s))
        restamped = [tick_of_cmd(f) for _, f in gw.forward.pop_released(math.inf)
                     if f.arbitration_id == message("DRIVE_CMD").frame_id]
    finally:
        bus.shutdown()
    due = [tick for tick, _ in sim.released(10**6)]
    assert due == restamped
    assert 0.7 * 400 < len(due) < 0.9 * 400


def tick_of_cmd(frame: can.Message) -> int:
    return int(Layout.of(frame.arbitration_id).decode(bytes(frame.data))["SyncTick"])
