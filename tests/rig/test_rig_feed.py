"""The rig feeds the MCU encoder edges ahead of its windows (``feed_s``) and withdraws them when a
command or release changes the world's future: the outputs are those of window-by-window
feeding, byte for byte, with commands, releases, host requests and a power cut mid-run."""

from __future__ import annotations

from dataclasses import fields
from typing import Any

import numpy as np
import pytest

from firmware_model.rig import Rig
from firmware_model.world import World
from protocol import encode

MS = 168_000


def _drive(decoder: str, feed_s: float, window_s: float) -> dict[str, Any]:
    rig = Rig(
        "full-rate", "paper", 3, decoder=decoder, window_s=window_s, feed_s=feed_s,
        config={"bias_time_ms": 50},
    )  # fmt: skip
    data = bytearray()
    cyc = []
    truth = []
    # (ms, action): commands and releases in motion, a request, a power cut and restart.
    plan = [
        (420, "command", (0.6, 0.2, 1.5)),
        (437, "command", (0.0, 0.9, -2.0)),
        (452, "host", encode("ping", {"token": 7}, 1)),
        (520, "cut", 580),
        (640, "command", (0.0, 0.0, 0.0)),
        (1000, "release", None),
    ]
    for ms in range(1, 1100, 3):
        while plan and plan[0][0] <= ms:
            _at, what, arg = plan.pop(0)
            if what == "command":
                rig.command(*arg)
            elif what == "release":
                rig.release()
            elif what == "host":
                rig.host_send(arg)
            else:
                rig.power_cut(rig.now + 1000, restart_at=arg * MS)
        out = rig.advance(ms * MS)
        data += out.serial_data
        cyc.append(out.serial_cycles)
        truth.append(out.truth.x_c_m)
    return {
        "data": bytes(data),
        "cycles": np.concatenate(cyc),
        "truth": np.concatenate(truth),
        "counters": rig.firmware_counters(),
        "stats": rig.stats(),
    }


@pytest.mark.parametrize("decoder", ["exti", "timer"])
def test_feeding_ahead_gives_the_bytes_of_window_by_window_feeding(decoder: str) -> None:
    ahead = _drive(decoder, 0.1, 0.001)
    plain = _drive(decoder, 0.0, 0.001)
    assert ahead["data"] == plain["data"] and len(ahead["data"]) > 10_000
    assert np.array_equal(ahead["cycles"], plain["cycles"])
    assert np.array_equal(ahead["truth"], plain["truth"])
    assert ahead["counters"] == plain["counters"]
    assert ahead["stats"] == plain["stats"]
    assert ahead["stats"].resets  # the power cut happened


def test_a_negative_feed_is_refused() -> None:
    with pytest.raises(ValueError, match="feed_s"):
        Rig("idle", feed_s=-1.0)


def test_peeking_at_edges_ahead_changes_nothing_in_the_run() -> None:
    """``World.peek_edges`` computes ahead; a command afterwards recomputes from its boundary."""

    def run(peek: bool) -> tuple[np.ndarray, ...]:
        w = World("full-rate", "paper", 5)
        parts = []
        seen: list[np.ndarray] = []
        for k in range(1, 60):
            if peek and k % 7 == 0:
                seen.append(w.peek_edges(w.cycle + (k % 5 + 1) * 20 * MS)[0])
            if k == 30:
                w.command(0.3, -0.2, 1.0)
            if k == 45:
                w.command(0.0, 0.0, 0.0)
            c = w.advance(k * 10 * MS + 3 * MS)
            parts.append(c)
        assert not peek or seen
        return tuple(
            np.concatenate([getattr(c, f) for c in parts])
            for f in ("edge_cycle", "edge_line", "gyro_value", "truth_x_c_m")
        )

    a, b = run(True), run(False)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert a[0].size > 5_000


@pytest.mark.parametrize("wheel", ["x", "y"])
def test_a_glitch_injected_inside_the_fed_ahead_span_reaches_the_mcu(wheel: str) -> None:
    """A wheel at rest is fed far ahead; a glitch injected inside that span is given to the MCU
    in time order, and the run is the one of window-by-window feeding."""

    def run(feed_s: float) -> tuple[bytes, dict[str, Any]]:
        rig = Rig("idle", "ideal", 3, feed_s=feed_s, config={"bias_time_ms": 0})
        data = bytearray(rig.advance_s(0.3).serial_data)
        rig.inject_encoder_glitch(wheel, rig.now + MS // 2)
        data += rig.advance_s(0.1).serial_data
        return bytes(data), rig.firmware_counters()["encoders"][wheel]

    ahead, plain = run(0.1), run(0.0)
    assert ahead == plain
    assert ahead[1]["illegal"] == 2 and ahead[1]["count"] == 0


def test_the_hand_out_is_the_chunk_a_board_needs() -> None:
    """``World.hand_out`` moves the world as ``advance`` does and returns the same arrays;
    the truth at the new cycle (computed when asked for) is the chunk's end point."""
    a, b = World("full-rate", "paper", 2), World("full-rate", "paper", 2)
    stops = [int(s) for s in np.cumsum(np.full(40, 7 * MS + 12_345))] + [int(2.9e8)]
    for k, until in enumerate(stops):
        if k == 20:
            for w in (a, b):
                w.inject_gyro_fault("drop", 3)
                w.command(0.2, 0.1, 0.5)
        c = a.advance(until)
        h = b.hand_out(until)
        for name in (f.name for f in fields(h)):
            assert np.array_equal(getattr(h, name), getattr(c, name)), name
        if k % 3 == 0:
            assert b.truth_now == c.end == a.truth_now
    assert a.measure_point() == b.measure_point()
