"""Same seed, options and host inputs at the same cycles: the same bytes, whatever the windows."""

from __future__ import annotations

import numpy as np
import pytest
from rig_helpers import PAPER_LINE_15, scenario

from firmware_model.rig import Rig
from protocol import encode

#: Host inputs at fixed cycles (168 MHz): requests, and a gyro fault from the world's side.
EVENTS: list[tuple[int, str, bytes]] = [
    (30_000_000, "host", encode("ping", {"token": 1}, 1)),
    (30_000_100, "host", encode("set_stream", {"divider": 1, "content": 7}, 2)),
    (60_000_000, "fault", b"crc"),
    (90_123_457, "host", encode("get_info", {}, 3)),
    (91_000_000, "host", encode("set_stream", {"divider": 2, "content": 1}, 4)),
    (120_000_001, "fault", b"drop"),
]


def _run(link: str, steps: list[int], window_s: float, seed: int = 11) -> tuple:
    rig = Rig(
        scenario(PAPER_LINE_15, tail_s=0.05),
        "paper",
        seed,
        link=link,
        window_s=window_s,
        config={"bias_time_ms": 100},
    )
    cyc, data, can = [], bytearray(), []
    events = list(EVENTS)
    for until in steps:
        while events and events[0][0] <= until:
            at, kind, payload = events.pop(0)
            o = rig.advance(at)
            cyc.append(o.serial_cycles)
            data += o.serial_data
            can += [(t, f.can_id, f.data) for t, f in o.can_frames]
            if kind == "host":
                rig.host_send(payload)
            else:
                rig.inject_gyro_fault(payload.decode(), 2)
        o = rig.advance(until)
        cyc.append(o.serial_cycles)
        data += o.serial_data
        can += [(t, f.can_id, f.data) for t, f in o.can_frames]
    return np.concatenate(cyc), bytes(data), can, rig.firmware_counters()


@pytest.mark.parametrize("link", ["serial", "can"])
def test_outputs_do_not_depend_on_the_windows(link: str) -> None:
    end = 168_000_000 * 3 // 4  # the start of the run: boot, bias, the first metre
    ten = list(range(1_680_000, end + 1, 1_680_000))
    rng = np.random.Generator(np.random.PCG64(3))
    rand = [*sorted(set(rng.integers(1, end, 60).tolist())), end]
    a = _run(link, ten, 0.01)
    b = _run(link, rand, 0.0037)
    assert np.array_equal(a[0], b[0]) and a[1] == b[1] and a[2] == b[2]
    assert a[3] == b[3]
    if link == "serial":
        assert len(a[1]) > 30_000 and not a[2]
    else:
        assert len(a[2]) > 1500 and not a[1]


def test_one_millisecond_windows_give_the_same_bytes() -> None:
    end = 168_000_000 * 3 // 4
    a = _run("serial", list(range(1_680_000, end + 1, 1_680_000)), 0.01)
    b = _run("serial", list(range(168_000, end + 1, 168_000)), 0.001)
    assert a[1] == b[1] and np.array_equal(a[0], b[0])


def test_another_seed_gives_other_bytes() -> None:
    end = 168_000_000 // 2
    steps = list(range(1_680_000, end + 1, 1_680_000))
    assert _run("serial", steps, 0.01, seed=11)[1] != _run("serial", steps, 0.01, seed=12)[1]
