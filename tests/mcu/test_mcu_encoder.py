"""Encoder-mode timers: x4 counting, 16-bit wrap and the digital input filter.

The filter and counter are checked against a brute-force reference that steps every sample
of the timer clock, written from the reference manual's description, not from the model.
"""

from __future__ import annotations

import numpy as np
import pytest
from numpy.typing import NDArray

from firmware_model.mcu import FILTER_TABLE, Mcu


def rm_direction(ch: int, rising: bool, other_high: bool, sms: int) -> int:
    """RM0090 "Counting direction versus encoder signals"."""
    if ch == 0:  # TI1FP1 edge: counted in modes 2 and 3
        if sms not in (2, 3):
            return 0
        return (-1 if rising else 1) if other_high else (1 if rising else -1)
    if sms not in (1, 3):  # TI2FP2 edge: counted in modes 1 and 3
        return 0
    return (1 if rising else -1) if other_high else (-1 if rising else 1)


def reference(
    edges: list[list[tuple[int, int]]],
    init: list[int],
    periods: list[int],
    ns: list[int],
    sms: int,
    reads: list[int],
    pol: tuple[int, int] = (0, 0),
) -> list[int]:
    """Net count before each read cycle, stepping every filter sample."""
    end = max(reads)
    transitions = []
    for ch in (0, 1):
        p, n = periods[ch], ns[ch]
        level = init[ch] ^ pol[ch]
        out = level
        run_level, run = level, 0
        ei = 0
        ev = edges[ch]
        for k in range(1, end // p + 2):
            c = k * p
            while ei < len(ev) and ev[ei][0] < c:  # a sample sees edges before it
                level = ev[ei][1] ^ pol[ch]
                ei += 1
            if level == run_level:
                run += 1
            else:
                run_level, run = level, 1
            if run >= n and run_level != out:
                out = run_level
                transitions.append((c, ch, out))
    transitions.sort()
    state = [init[0] ^ pol[0], init[1] ^ pol[1]]
    counts = []
    total = 0
    ti = 0
    for t in sorted(reads):
        while ti < len(transitions) and transitions[ti][0] < t:
            c, ch, new = transitions[ti]
            total += rm_direction(ch, new == 1, state[1 - ch] == 1, sms)
            state[ch] = new
            ti += 1
        counts.append(total)
    return counts


def random_inputs(
    rng: np.random.Generator, n: int, max_gap: int, min_gap: int = 1
) -> tuple[NDArray[np.int64], NDArray[np.uint8], NDArray[np.uint8]]:
    cyc = 10 + np.cumsum(rng.integers(min_gap, max_gap, n)).astype(np.int64)
    pins = rng.integers(2, 4, n).astype(np.uint8)  # TIM3: CH1 = pin 2, CH2 = pin 3
    lv = np.zeros(n, np.uint8)
    state = {2: 0, 3: 0}
    for i in range(n):
        state[int(pins[i])] ^= 1
        lv[i] = state[int(pins[i])]
    return cyc, pins, lv


@pytest.mark.parametrize("clean", [False, True])
@pytest.mark.parametrize("n_chunks", [1, 9, 500])
@pytest.mark.parametrize(
    ("icf", "sms", "seed"), [(0, 3, 1), (3, 3, 2), (3, 1, 3), (5, 2, 4), (12, 3, 5), (14, 3, 6)]
)
def test_filter_and_counting_match_a_sample_by_sample_reference(
    icf: int, sms: int, seed: int, n_chunks: int, clean: bool
) -> None:
    """Glitchy inputs, and clean ones (every pulse outlasts the filter: its fast path)."""
    rng = np.random.Generator(np.random.PCG64(seed))
    _div, n_samples, _dts = FILTER_TABLE[icf]
    mcu = Mcu()
    tim = mcu.tim3
    tim.configure_encoder(sms=sms, ic1f=icf, ic2f=icf)
    tim.enable()
    period = tim.filter_setting(1)[0]
    assert tim.filter_setting(1)[1] == n_samples
    # Pulses from 1 cycle to a few times the filter length: many are glitches.
    span = period * n_samples
    low = span + 2 * period if clean else 1
    cyc, pins, lv = random_inputs(rng, 1500, max(3 * span, 2 * low), low)
    end = int(cyc[-1]) + 4 * period * n_samples
    reads = [*sorted(rng.integers(1, end, 60).tolist()), end]
    chunks = np.array_split(np.arange(cyc.size), n_chunks)
    got = []
    ri = 0
    for chunk in chunks:
        if not chunk.size:
            continue
        a, b = int(chunk[0]), int(chunk[-1]) + 1
        mcu.gpio.schedule_edges(cyc[a:b], pins[a:b], lv[a:b])
        horizon = int(cyc[b]) if b < cyc.size else end + 1
        while ri < len(reads) and reads[ri] <= horizon:
            mcu.run_until(reads[ri])
            got.append(tim.counts)
            ri += 1
    edges: list[list[tuple[int, int]]] = [[], []]
    for c, p, v in zip(cyc.tolist(), pins.tolist(), lv.tolist(), strict=True):
        edges[p - 2].append((c, v))
    want = reference(edges, [0, 0], [period, period], [n_samples, n_samples], sms, reads)
    assert got == want
    assert any(g != 0 for g in got)


def test_glitch_shorter_than_the_filter_is_rejected_and_a_longer_one_counts() -> None:
    mcu = Mcu()
    tim = mcu.tim3
    tim.configure_encoder(sms=3, ic1f=3, ic2f=3)  # fCK_INT = 84 MHz (2 CPU cycles), N = 8
    tim.enable()
    # TI1 high from 1001 to 1014: the samples at 1002, 1004 .. 1014 see it: 7 < 8, rejected.
    mcu.gpio.schedule_edges([1001, 1014], [2, 2], [1, 0])
    mcu.run_until(3000)
    assert tim.counts == 0
    # High from 3001 to 3016: samples 3002 .. 3016 (a sample sees edges before it): 8.
    mcu.gpio.schedule_edges([3001, 3016], [2, 2], [1, 0])
    mcu.run_until(3016)
    assert tim.counts == 0
    mcu.run_until(3017)
    assert tim.counts == 1  # TI1 rose while TI2 was low: up, at the 8th sample (3016)
    mcu.run_until(3032)
    assert tim.counts == 1
    mcu.run_until(3033)
    assert tim.counts == 0  # the fall, 8 samples later (3018 .. 3032): down


def forward(n_edges: int, start: int, gap: int, pins: tuple[int, int] = (2, 3)) -> tuple:
    """A leads B: A rises, B rises, A falls, B falls ... (counts up)."""
    k = np.arange(n_edges)
    cyc = start + k * gap
    pin = np.where(k % 2 == 0, pins[0], pins[1]).astype(np.uint8)
    lv = ((k // 2) % 2 == 0).astype(np.uint8)
    return cyc.astype(np.int64), pin, lv


def test_tim3_wraps_at_16_bits_up_and_down() -> None:
    mcu = Mcu()
    mcu.tim3.configure_encoder(sms=3)
    mcu.tim3.enable()
    cyc, pin, lv = forward(70_000, 100, 50)
    mcu.gpio.schedule_edges(cyc, pin, lv)
    mcu.run_until(int(cyc[-1]) + 100)
    assert mcu.tim3.counts == 70_000
    assert mcu.tim3.cnt == 70_000 - 65_536
    mcu.tim3.cnt = 0
    # One step backwards from 0 wraps to 0xFFFF: B falls while A is low.
    last_a, last_b = int(lv[-2]), int(lv[-1])
    assert (last_a, last_b) == (0, 0)
    t = int(cyc[-1]) + 200
    mcu.gpio.schedule_edges([t], [3], [1])  # B rises while A low: down
    mcu.run_until(t + 100)
    assert mcu.tim3.cnt == 0xFFFF


def test_tim2_is_32_bit_unless_arr_says_otherwise() -> None:
    mcu = Mcu()
    mcu.tim2.configure_encoder(sms=3)
    mcu.tim2.enable()
    cyc, pin, lv = forward(70_000, 100, 50, pins=(0, 1))
    mcu.gpio.schedule_edges(cyc, pin, lv)
    mcu.run_until(int(cyc[-1]) + 100)
    assert mcu.tim2.cnt == 70_000
    mcu.tim2.configure_encoder(sms=3, arr=0xFFFF)
    assert mcu.tim2.cnt == 70_000 % 65_536


def test_polarity_reverses_and_modes_count_x2() -> None:
    cyc, pin, lv = forward(4000, 100, 60)
    results = {}
    for name, kwargs in {
        "x4": {"sms": 3},
        "inverted": {"sms": 3, "cc1p": True},
        "ti1": {"sms": 2},
        "ti2": {"sms": 1},
    }.items():
        mcu = Mcu()
        mcu.tim3.configure_encoder(**kwargs)  # type: ignore[arg-type]
        mcu.tim3.enable()
        mcu.gpio.schedule_edges(cyc, pin, lv)
        mcu.run_until(int(cyc[-1]) + 100)
        results[name] = mcu.tim3.counts
    assert results == {"x4": 4000, "inverted": -4000, "ti1": 2000, "ti2": 2000}


def test_disabled_timer_holds_and_reconfiguration_keeps_the_count() -> None:
    cyc, pin, lv = forward(400, 100, 60)
    mcu = Mcu()
    mcu.tim3.configure_encoder(sms=3)
    mcu.gpio.schedule_edges(cyc[:100], pin[:100], lv[:100])
    mcu.run_until(int(cyc[99]) + 50)
    assert mcu.tim3.counts == 0  # not enabled yet
    mcu.tim3.enable()
    mcu.gpio.schedule_edges(cyc[100:200], pin[100:200], lv[100:200])
    mcu.run_until(int(cyc[199]) + 50)
    assert mcu.tim3.counts == 100
    mcu.tim3.disable()
    mcu.gpio.schedule_edges(cyc[200:300], pin[200:300], lv[200:300])
    mcu.run_until(int(cyc[299]) + 50)
    assert mcu.tim3.counts == 100
    mcu.tim3.enable()
    mcu.gpio.schedule_edges(cyc[300:], pin[300:], lv[300:])
    mcu.run_until(int(cyc[-1]) + 50)
    assert mcu.tim3.counts == 200


def test_bad_configuration_is_refused() -> None:
    mcu = Mcu()
    with pytest.raises(ValueError, match="SMS"):
        mcu.tim3.configure_encoder(sms=0)
    with pytest.raises(ValueError, match="IC1F"):
        mcu.tim3.configure_encoder(sms=3, ic1f=16)
    with pytest.raises(ValueError, match="ARR"):
        mcu.tim3.configure_encoder(sms=3, arr=1 << 16)
    with pytest.raises(ValueError, match="configure"):
        mcu.tim2.enable()
