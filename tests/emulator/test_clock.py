"""The rig clock's tick of now (emulator.clock.RigClock.tick_now), on a fake time source."""

from emulator.clock import RigClock


def test_tick_now_is_the_served_tick_or_later_while_catching_up() -> None:
    t = [100.0]
    clock = RigClock(0.002, 0.0005, spin_s=0.0, now=lambda: t[0])
    assert clock.tick_now() == 0, "before the first tick"
    clock.start(delay_s=0.0)
    t[0] = 100.0005
    assert clock.wait() == 0 and clock.tick_now() == 0
    t[0] = 100.5005  # a 0.5 s stall: tick 250's period, tick 1 still to serve
    assert clock.tick_now() == 250
    assert clock.wait() == 1 and clock.tick_now() == 250
