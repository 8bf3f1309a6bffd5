"""The host side of the rig: requests in every state on both links, reply times, scheduling."""

from __future__ import annotations

import pytest
from rig_helpers import run

from firmware_model.rig import Rig
from protocol import DeviceState, PoseJoiner, StatusFlag, StreamDecoder, encode

MS = 168_000


def _replies(rig: Rig, data: bytes, cans: list[tuple[int, int, bytes]]) -> list:
    if rig.link == "serial":
        return [f for f in StreamDecoder().feed(data) if f.type not in ("pose", "velocity", "raw")]
    joiner = PoseJoiner()
    tunnel = StreamDecoder()
    out = []
    for _t, cid, payload in cans:
        _p, frame = joiner.feed(cid, payload)
        if frame is not None and frame.type == "tunnel_to_host":
            out += tunnel.feed(frame.fields["data"])
    return out


@pytest.mark.parametrize("link", ["serial", "can"])
def test_requests_are_answered_in_bias_estimation_ready_and_fault(link: str) -> None:
    rig = Rig("idle", "ideal", 2, link=link, config={"bias_time_ms": 300})
    seq = 0
    seen: list[tuple[DeviceState, int, str]] = []
    for wait_s, fault in ((0.05, None), (0.4, None), (0.1, "stop")):
        run(rig, wait_s)
        if fault:
            rig.inject_gyro_fault(fault)
            run(rig, 0.05)
        state = rig.firmware.state
        sent = rig.now
        for name, fields in (("ping", {"token": seq}), ("get_info", {})):
            seq += 1
            rig.request(name, fields, seq)
        r = run(rig, 0.01)
        replies = _replies(rig, bytes(r.serial), r.can)
        assert sorted(f.fields["req_seq"] for f in replies) == [seq - 1, seq]
        info = next(f for f in replies if f.type == "info")
        assert info.fields["status"] & 3 == state
        seen.append((state, sent, link))
    assert [s for s, _, _ in seen] == [
        DeviceState.BIAS_ESTIMATION,
        DeviceState.READY,
        DeviceState.FAULT,
    ]


def test_set_pose_during_bias_estimation_is_applied() -> None:
    rig = Rig("idle", "ideal", 2, config={"bias_time_ms": 300})
    run(rig, 0.05)
    rig.request("set_pose", {"x_m": 1.5, "y_m": -2.0, "heading_rad": 1.0}, 9)
    r = run(rig, 0.02)
    assert rig.firmware.state == DeviceState.BIAS_ESTIMATION
    flagged = [p for p in r.poses if p[4] & StatusFlag.POSE_SET]
    assert len(flagged) == 1
    _t, x, y, h, _status, _seq = r.poses[-1]
    assert (x, y) == (1.5, -2.0) and abs(h - 1.0) < 1e-9
    r = run(rig, 0.4)
    _t, x, y, _h, status, _seq = r.poses[-1]
    assert status & 3 == DeviceState.READY and abs(x - 1.5) < 1e-5 and abs(y + 2.0) < 1e-5


def test_host_bytes_go_back_to_back_from_now() -> None:
    rig = Rig("idle", "ideal", 2, config={"bias_time_ms": 0})
    run(rig, 0.01)
    char = rig.mcu.usart2.char_cycles
    t0 = rig.now
    frame = encode("ping", {"token": 3}, 1)
    assert rig.host_write(frame) and rig.host_write(frame)
    assert rig._host_free == t0 + 2 * len(frame) * char  # the second follows the first
    r = run(rig, 0.005)
    pongs = [f for f in StreamDecoder().feed(bytes(r.serial)) if f.type == "pong"]
    assert len(pongs) == 2
    assert rig.firmware.serial_parser.counters.frames == 2


def test_reply_latency_on_can() -> None:
    rig = Rig("idle", "ideal", 2, link="can", config={"bias_time_ms": 0})
    run(rig, 0.01)
    t0 = rig.now
    rig.request("get_config", {"param_id": 10}, 4)
    out = rig.advance(rig.now + 10 * MS)
    tunnel = [t for t, f in out.can_frames if f.can_id == 0x108]
    assert tunnel and tunnel[-1] - t0 < 2 * MS  # request and reply, ~2 x 2 frames of ~110 us


def test_another_clock_runs_the_same_firmware() -> None:
    rig = Rig("idle", "ideal", 2, clock_hz=84_000_000, config={"bias_time_ms": 0})
    assert rig.mcu.clock.apb1_div == 2  # PCLK1 = 42 MHz: 1 Mbit/s CAN and 921 600 baud
    run(rig, 0.005)
    rig.request("get_info", {}, 1)
    r = run(rig, 0.01)
    info = next(f for f in StreamDecoder().feed(bytes(r.serial)) if f.type == "info")
    assert info.fields["clock_hz"] == 84_000_000
    assert abs(info.fields["uptime_us"] - 5_000) < 1_000  # device time in microseconds
    t = [p[0] for p in r.poses]
    assert t[0] == 4_000 and t == list(range(4_000, 4_000 + 1_000 * len(t), 1_000))


def test_a_clock_without_whole_microseconds_is_refused() -> None:
    from firmware_model.firmware import FirmwareError

    with pytest.raises(FirmwareError, match="whole microseconds"):
        Rig("idle", "ideal", 2, clock_hz=100_010_000)
