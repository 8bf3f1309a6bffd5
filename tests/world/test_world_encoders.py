"""Quadrature edges: ordering, Gray sequence, phase/duty errors, jitter, bounce, counts."""

from __future__ import annotations

import math

import numpy as np
import pytest

from firmware_model.world import World, profile_from_dict, scenario_from_dict

CLOCK = 168_000_000


def _back_and_forth() -> dict:
    return {
        "name": "bf", "description": "bf", "settle_s": 0.05, "tail_s": 0.05,
        "speed_mps": 0.6, "accel_mps2": 2.0,
        "segments": [
            {"type": "line", "by_m": [0.3, 0.2]},
            {"type": "line", "by_m": [-0.5, -0.1]},
            {"type": "spin", "angle_deg": 120.0},
            {"type": "line", "by_m": [0.1, -0.4]},
        ],
    }  # fmt: skip


@pytest.mark.parametrize("profile", ["ideal", "paper", "harsh"])
def test_edges_strictly_increase_per_channel_and_form_a_gray_sequence(profile, gray):
    c = World(scenario_from_dict(_back_and_forth(), "s"), profile, seed=11).run()
    assert c.edge_cycle.size > 10_000
    assert np.all(np.diff(c.edge_cycle) >= 0)
    for line in range(4):
        assert np.all(np.diff(c.edge_cycle[c.edge_line == line]) > 0)
    for wheel in range(2):
        m = (c.edge_line // 2) == wheel
        real = ~c.edge_glitch[m]
        assert np.all(np.diff(c.edge_cycle[m]) > 0)
        # Drop the bounce pulses: what is left must step one Gray position at a time.
        line, level = c.edge_line[m][real], c.edge_level[m][real]
        states = np.concatenate(([0], gray(line, level, wheel)))
        steps = np.diff(states) % 4
        assert np.all((steps == 1) | (steps == 3))
        # Each edge really changes its line's level.
        for ln in (2 * wheel, 2 * wheel + 1):
            lv = c.edge_level[c.edge_line == ln]
            assert np.all(np.diff(lv.astype(int)) != 0)
            assert lv[0] == 1  # lines start low
    if profile == "harsh":
        assert c.edge_glitch.sum() > 0


def test_bounces_are_short_same_line_pulses_back_to_the_old_level():
    c = World(scenario_from_dict(_back_and_forth(), "s"), "harsh", seed=5).run()
    g = np.flatnonzero(c.edge_glitch)
    assert g.size >= 20 and g.size % 2 == 0
    # Per wheel, a bounce is two consecutive flagged edges on one line, right after a real
    # edge of that line, 50..300 ns wide (harsh profile).
    for wheel in range(2):
        idx = np.flatnonzero((c.edge_line // 2) == wheel)
        flags = c.edge_glitch[idx]
        starts = idx[np.flatnonzero(flags & ~np.roll(flags, 1))]
        for s in starts[:50]:
            before = idx[np.searchsorted(idx, s) - 1]
            assert c.edge_line[s] == c.edge_line[before]
            pair = idx[np.searchsorted(idx, s) : np.searchsorted(idx, s) + 2]
            assert np.all(c.edge_glitch[pair])
            assert c.edge_line[pair[0]] == c.edge_line[pair[1]]
            assert c.edge_level[pair[0]] != c.edge_level[before]
            assert c.edge_level[pair[1]] == c.edge_level[before]
            width_ns = (c.edge_cycle[pair[1]] - c.edge_cycle[pair[0]]) / CLOCK * 1e9
            assert 50.0 - 6.0 <= width_ns <= 300.0 + 6.0


def test_phase_and_duty_errors_place_the_edges(profile_dict):
    prof = profile_from_dict(
        profile_dict(
            "ideal", encoders__x__phase_error_deg=12.0, encoders__x__duty_error_a=0.03,
            encoders__x__duty_error_b=-0.02,
        ),
        "p",
    )  # fmt: skip
    sc = {
        "name": "c", "description": "c", "settle_s": 0.0, "tail_s": 0.0, "speed_mps": 0.5,
        "accel_mps2": 3.0, "segments": [{"type": "line", "by_m": [0.5, 0.0]}],
    }  # fmt: skip
    c = World(scenario_from_dict(sc, "s"), prof, seed=1).run()
    m = c.edge_line < 2
    cyc = c.edge_cycle[m].astype(float)
    ln, lv = c.edge_line[m], c.edge_level[m]
    # Constant-speed middle part: spacing of edges within one quadrature cycle (4 counts).
    kind = ln * 2 + lv  # 1 = A rise, 3 = B rise, 0 = A fall, 2 = B fall
    a_rise = np.flatnonzero(kind == 1)
    a_rise = a_rise[(a_rise > a_rise.size // 4) & (a_rise < 3 * a_rise.size // 4)]
    period = cyc[a_rise + 4] - cyc[a_rise]
    to_b_rise = (cyc[a_rise + 1] - cyc[a_rise]) / period * 4
    to_a_fall = (cyc[a_rise + 2] - cyc[a_rise]) / period * 4
    to_b_fall = (cyc[a_rise + 3] - cyc[a_rise]) / period * 4
    assert np.all(kind[a_rise + 1] == 3) and np.all(kind[a_rise + 2] == 0)
    assert np.median(to_b_rise) == pytest.approx(1 + 12 / 90, abs=0.01)
    assert np.median(to_a_fall) == pytest.approx(2 + 4 * 0.03, abs=0.01)
    assert np.median(to_b_fall) == pytest.approx(3 + 12 / 90 - 4 * 0.02, abs=0.01)


def test_jitter_delays_each_edge_by_at_most_the_configured_jitter(profile_dict):
    base = World(scenario_from_dict(_back_and_forth(), "s"), "ideal", seed=3).run()
    prof = profile_from_dict(
        profile_dict("ideal", encoders__x__jitter_ns=400.0, encoders__y__jitter_ns=400.0), "p"
    )
    jit = World(scenario_from_dict(_back_and_forth(), "s"), prof, seed=3).run()
    for wheel in range(2):
        a = base.edge_cycle[(base.edge_line // 2) == wheel]
        b = jit.edge_cycle[(jit.edge_line // 2) == wheel]
        assert a.size == b.size
        d = (b - a) / CLOCK * 1e9
        assert d.min() >= 0.0
        assert d.max() <= 400.0 + 2 * 1e9 / CLOCK
        assert d.mean() == pytest.approx(200.0, rel=0.1)


def test_reversed_wiring_counts_down(profile_dict, quad):
    prof = profile_from_dict(profile_dict("ideal", encoders__x__direction=-1), "p")
    sc = {
        "name": "c", "description": "c", "settle_s": 0.0, "tail_s": 0.0, "speed_mps": 0.5,
        "accel_mps2": 3.0, "segments": [{"type": "line", "by_m": [0.2, 0.0]}],
    }  # fmt: skip
    c = World(scenario_from_dict(sc, "s"), prof, seed=1).run()
    n, bad = quad(c.edge_line, c.edge_level, 0)
    assert bad == 0
    assert abs(n + 0.2 * 4096 / (math.pi * 0.038)) <= 1


@pytest.mark.parametrize("profile", ["paper", "harsh"])
def test_decoded_counts_match_the_shaft_position_within_one_count(profile, quad):
    w = World(scenario_from_dict(_back_and_forth(), "s"), profile, seed=8)
    c = w.run()
    for wheel, counts in ((0, c.truth_counts_x), (1, c.truth_counts_y)):
        n, _ = quad(c.edge_line[~c.edge_glitch], c.edge_level[~c.edge_glitch], wheel)
        assert abs(n) > 500
        assert abs(n - (counts[-1] - counts[0])) <= 1.0
