"""The link's delay line (rig.link.delayline): cuts, leads, order and the per-frame draws of
loss and jitter, on plain numbers."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from rig.link.delayline import SAME_START_S, DelayLine, FrameDraws, link_lines


def test_a_cut_drops_what_arrives_during_it_whatever_its_stamp() -> None:
    line: DelayLine[str] = DelayLine(0.46)
    line.cut(1.0, 0.3)
    assert line.push(1.1, "during", start=0.99) is None
    assert line.push(1.31, "after", start=1.29) == pytest.approx(1.29 + 0.46)


def test_items_leave_the_line_their_lead_before_they_are_due_in_order() -> None:
    line: DelayLine[str] = DelayLine(0.46)
    assert line.push(1.0, "a", lead=0.3) == pytest.approx(1.46)
    line.delay = 0.3
    assert line.push(1.002, "b", start=1.1, lead=0.3) == pytest.approx(1.46), "never due before a"
    assert line.next_release() == pytest.approx(1.16)
    assert line.pop_released(1.159) == []
    assert line.pop_released(1.16) == [(pytest.approx(1.46), "a"), (pytest.approx(1.46), "b")]


def test_an_item_stamped_before_a_queued_one_is_due_at_its_own_time_but_leaves_after_it() -> None:
    """A controller's held output stamped with the tick after its last answer, then the late
    answer to the sensors it waited for: each due one round trip after its own stamp, in the
    order they came (E2E alive counters)."""
    line: DelayLine[str] = DelayLine(0.46)
    line.push(1.05, "hold", start=1.0, lead=0.3)
    assert line.push(1.06, "answer", start=0.99, lead=0.3) == pytest.approx(1.45)
    assert line.pop_released(1.155) == [], "waits for the hold"
    assert line.pop_released(1.16) == [(pytest.approx(1.46), "hold"),
                                       (pytest.approx(1.45), "answer")]


# -- per-frame draws: the gateway's and SIL's (rig.link.simlink) -------------------------------

pushes = st.lists(st.tuples(st.floats(0.0, 0.01), st.floats(0.0, 0.02)), min_size=1,
                  max_size=60)


@settings(max_examples=80, deadline=None)
@given(pushes, st.floats(0.0, 0.5), st.floats(0.0, 0.05), st.floats(0.0, 0.5),
       st.integers(0, 2**32))
def test_jitter_never_releases_a_frame_before_the_one_pushed_before_it(
        steps, delay, jitter, loss, seed) -> None:
    """Arrivals ``gap`` apart, each stamped ``back`` before its arrival: frames leave in the
    order they came; a frame that started no earlier than the one before is due no earlier
    than it, and no later than its own start + delay + jitter or that one's due."""
    line: DelayLine[int] = DelayLine(delay, jitter, loss, seed)
    now, pushed, last = 10.0, [], (float("-inf"), float("-inf"))
    for i, (gap, back) in enumerate(steps):
        now += gap
        start = now - back
        due = line.push(now, i, start=start, key=(0x101, i))
        if due is None:
            continue
        assert due >= start + delay
        if start >= last[0] - SAME_START_S:
            assert last[1] <= due <= max(last[1], start + delay + jitter) + 1e-12
            last = (start, due)
        pushed.append(i)
    assert line.pop_due(float("inf")) == pushed
    assert line.dropped == len(steps) - len(pushed)


@given(st.integers(0, 2**32), st.lists(st.integers(0, 2**20), min_size=1, max_size=30,
                                        unique=True))
def test_a_frame_s_draw_depends_on_its_seed_and_key_only(seed, ticks) -> None:
    """The same frames, alone or among others, through two lines of one seed: the same losses
    and the same jitter (SIL models fewer frames than the rig bus carries)."""
    alone: DelayLine[int] = DelayLine(0.1, 0.01, 0.3, seed)
    mixed: DelayLine[int] = DelayLine(0.1, 0.01, 0.3, seed)
    got_alone, got_mixed = [], []
    for n, tick in enumerate(sorted(ticks)):
        now = 1.0 + n  # a second apart: no order effects
        got_alone.append(alone.due(now, key=(0x181, tick)))
        mixed.due(now - 0.5, key=(0x700, tick))
        got_mixed.append(mixed.due(now, key=(0x181, tick)))
    assert got_alone == got_mixed
    assert FrameDraws(seed).uniforms(0x181, ticks[0]) != FrameDraws(seed + 1).uniforms(
        0x181, ticks[0])


def test_loss_and_jitter_have_their_configured_distributions() -> None:
    """20 000 frames a second apart: lost at the configured rate (binomial, within 4 sigma),
    jitter uniform on [0, jitter) (Kolmogorov-Smirnov, 1 %), loss and jitter independent."""
    loss, jitter, n = 0.05, 0.01, 20_000
    line: DelayLine[int] = DelayLine(0.0, jitter, loss, seed=2)
    dues = [line.due(float(k), key=(0x101, k)) for k in range(n)]
    extra = np.array([d - k for k, d in enumerate(dues) if d is not None]) / jitter
    assert abs(line.dropped - loss * n) <= 4 * math.sqrt(n * loss * (1 - loss))
    assert stats.kstest(extra, "uniform").pvalue > 0.01
    draws = FrameDraws(2)
    u = np.array([draws.uniforms(0x181, k) for k in range(n)])
    assert abs(np.corrcoef(u[:, 0], u[:, 1])[0, 1]) < 4 / math.sqrt(n)


def test_the_gateway_and_sil_draw_from_the_seeds_of_the_same_lines() -> None:
    """hil.toml [link]: the forward line draws from ``seed``, the return line from
    ``seed + 1``, for the gateway and SIL alike (rig.link.delayline.link_lines)."""
    cfg = {"forward_delay_s": 0.46, "return_delay_s": 0.0, "jitter_s": 0.01, "loss": 0.02,
           "seed": 2}
    forward, back = link_lines(cfg)
    assert (forward.delay, back.delay, forward.jitter, back.loss) == (0.46, 0.0, 0.01, 0.02)
    assert forward.draws.uniforms(0x101, 7) == FrameDraws(2).uniforms(0x101, 7)
    assert back.draws.uniforms(0x101, 7) == FrameDraws(3).uniforms(0x101, 7)
