"""The command handler: every request answered once, in every state, with the right codes."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from firmware_model.firmware import BoardOptions, Link
from firmware_model.mcu import FlashLayout
from protocol import (
    BY_NAME,
    PARAMS,
    PARAMS_BY_NAME,
    PROTOCOL_MAJOR,
    PROTOCOL_MINOR,
    DeviceState,
    ErrorCode,
    Param,
    ResetKind,
    StatusFlag,
    encode,
)
from protocol.framing import encode_raw_payload

sys.path.insert(0, str(Path(__file__).parent))
from test_fw_device_bench import HZ, MS, Board

KX = PARAMS_BY_NAME["k_x"]
_RESET = BY_NAME["reset"].type_id
_REBOOT = bytes([ResetKind.REBOOT])


def _every_request(board: Board, seq0: int) -> dict[int, set[str]]:
    """Send one request of every type (and one of an unknown type); return seq -> allowed
    reply types."""
    reqs: list[tuple[str, dict[str, float]]] = [
        ("ping", {"token": 0xABCD}),
        ("get_info", {}),
        ("get_config", {"param_id": KX.id}),
        ("set_config", {"param_id": KX.id, "value": KX.default}),
        ("set_pose", {"x_m": 0.25, "y_m": -0.5, "heading_rad": 0.5}),
        ("set_stream", {"divider": 1, "content": 1}),
        ("reset", {"kind": int(ResetKind.POSE)}),
    ]
    allowed: dict[int, set[str]] = {}
    seq = seq0
    for name, fields in reqs:
        board.request(name, fields, seq, scaled=name != "set_config")
        allowed[seq] = set(BY_NAME[name].replies)
        seq += 1
    board.send(encode_raw_payload(0x5A, b"", seq))  # a type this device does not implement
    allowed[seq] = {"nack"}
    return allowed


def _check_answered(board: Board, allowed: dict[int, set[str]]) -> None:
    for seq, types in allowed.items():
        reply = board.reply_to(seq)  # exactly one reply with this req_seq
        assert reply.type in types, (seq, reply)
        if reply.type == "nack":
            assert reply.fields["error"] == ErrorCode.UNKNOWN_TYPE


def test_requests_are_answered_in_boot_and_fault() -> None:
    board = Board({"bias_time_ms": 100}, gyro=False)
    board.run_ms(3)
    assert board.fw.state == DeviceState.BOOT
    answers = _every_request(board, 10)
    board.run_ms(20)
    _check_answered(board, answers)
    assert board.poses()[-1].fields["status"] & 3 == DeviceState.BOOT
    board.run_ms(1000)  # no gyro frame for a second after boot: FAULT
    assert board.fw.state == DeviceState.FAULT
    answers = _every_request(board, 40)
    board.run_ms(20)
    _check_answered(board, answers)
    status = board.poses()[-1].fields["status"]
    assert status & 3 == DeviceState.FAULT and status & StatusFlag.GYRO_TIMEOUT


def test_requests_are_answered_during_bias_estimation_and_ready() -> None:
    board = Board({"bias_time_ms": 300})
    board.run_ms(50)
    assert board.fw.state == DeviceState.BIAS_ESTIMATION
    answers = _every_request(board, 60)
    board.run_ms(20)
    _check_answered(board, answers)
    # set_pose was applied while estimating (not refused, not deferred to READY)
    p = board.poses()[-1].fields
    assert p["status"] & 3 == DeviceState.BIAS_ESTIMATION
    flagged = [q for q in board.poses() if q.fields["status"] & StatusFlag.POSE_SET]
    assert len(flagged) == 2  # the set_pose and the reset POSE, each latched once
    assert (
        abs(flagged[0].fields["x_m"] - 0.25) < 1e-9 and abs(flagged[0].fields["y_m"] + 0.5) < 1e-9
    )
    board.run_ms(300)
    assert board.fw.state == DeviceState.READY
    answers = _every_request(board, 80)
    board.run_ms(20)
    _check_answered(board, answers)


def test_replies_come_within_10_ms_of_the_last_request_byte() -> None:
    board = Board({"bias_time_ms": 0}, precise=True)
    board.run_ms(5)
    worst = 0
    for i in range(20):
        board.request("get_config", {"param_id": 1 + i % 24}, i)
        sent = board._host_free
        board.run_ms(3)
        t = next(t for t, f in board.frames if f.type != "pose" and f.fields.get("req_seq") == i)
        worst = max(worst, t - sent)
    assert 0 < worst < 10 * MS
    assert worst < MS  # in fact well within 1 ms at this load


@pytest.mark.parametrize("p", PARAMS, ids=[p.name for p in PARAMS])
def test_out_of_range_values_are_refused_with_the_parameter_named(p: Param) -> None:
    board = Board({"bias_time_ms": 0}, gyro=False)
    board.run_ms(2)
    before = board.fw.store.ram[p.id]
    for seq, value in ((1, p.lo - 1), (2, p.hi + 1)):
        board.request("set_config", {"param_id": p.id, "value": value}, seq, scaled=False)
    board.request("get_config", {"param_id": p.id}, 3)
    board.run_ms(5)
    for seq in (1, 2):
        r = board.reply_to(seq)
        assert r.type == "nack"
        assert (r.fields["error"], r.fields["param_id"], r.fields["req_type"]) == (
            ErrorCode.OUT_OF_RANGE,
            p.id,
            BY_NAME["set_config"].type_id,
        )
    assert board.reply_to(3).fields["value"] == before  # a NACK changed nothing
    assert not board.fw.store.unsaved


def test_other_refusals_carry_their_codes() -> None:
    board = Board({"bias_time_ms": 0})
    board.run_ms(2)
    dir_x = PARAMS_BY_NAME["dir_x"]
    board.request("set_config", {"param_id": dir_x.id, "value": 0}, 1, scaled=False)  # enum gap
    board.request("set_config", {"param_id": 99, "value": 0}, 2, scaled=False)
    board.request("get_config", {"param_id": 0}, 3)
    board.send(encode("set_config", {"param_id": 10, "value": 5}, 4, scaled=False)[:8])  # junk
    short = encode_raw_payload(BY_NAME["set_config"].type_id, b"\x0a\x00", 5)  # 2 of 6 bytes
    board.send(short)
    board.request("reset", {"kind": 7}, 6, unchecked=True)
    board.request("reset", {"kind": int(ResetKind.BIAS)}, 7)  # bias_time_ms = 0
    board.request("set_stream", {"divider": 1001, "content": 1}, 8, unchecked=True)
    board.request("set_stream", {"divider": 1, "content": 0}, 9, unchecked=True)
    board.request("set_stream", {"divider": 1, "content": 8}, 10, unchecked=True)
    board.run_ms(10)
    want = {
        1: (ErrorCode.BAD_VALUE, dir_x.id),
        2: (ErrorCode.UNKNOWN_PARAM, 99),
        3: (ErrorCode.UNKNOWN_PARAM, 0),
        5: (ErrorCode.BAD_LENGTH, 0),
        6: (ErrorCode.BAD_VALUE, 0),
        7: (ErrorCode.BAD_STATE, PARAMS_BY_NAME["bias_time_ms"].id),
        8: (ErrorCode.OUT_OF_RANGE, PARAMS_BY_NAME["stream_divider"].id),
        9: (ErrorCode.OUT_OF_RANGE, PARAMS_BY_NAME["stream_content"].id),
        10: (ErrorCode.OUT_OF_RANGE, PARAMS_BY_NAME["stream_content"].id),
    }
    for seq, (code, pid) in want.items():
        r = board.reply_to(seq)
        assert r.type == "nack" and (r.fields["error"], r.fields["param_id"]) == (code, pid)
    # the cut frame (seq 4) fails its CRC: no reply, the host's retry covers it
    assert not [f for f in board.replies() if f.fields.get("req_seq") == 4]


def test_frames_of_device_types_and_other_versions_get_no_reply() -> None:
    board = Board({"bias_time_ms": 0})
    board.run_ms(2)
    board.send(encode("ack", {"req_type": 0x40, "req_seq": 1}, 1, scaled=False))
    v2 = bytearray(encode("ping", {"token": 1}, 2))
    v2[2] = 2
    import zlib

    v2[-4:] = zlib.crc32(bytes(v2[:-4])).to_bytes(4, "little")
    board.send(bytes(v2))
    board.request("ping", {"token": 3}, 3)
    board.run_ms(5)
    assert [f.fields["req_seq"] for f in board.replies()] == [3]
    c = board.fw.counters
    assert (c.not_requests, c.bad_version, c.requests) == (1, 1, 3)


def test_ping_and_info_carry_device_time_and_identity() -> None:
    board = Board({"bias_time_ms": 0, "step_us": 2000}, precise=True)
    board.run_ms(7)
    board.request("ping", {"token": 0xCAFEF00D}, 1)
    board.request("get_info", {}, 2)
    start = board._host_free
    board.run_ms(5)
    pong, info = board.reply_to(1), board.reply_to(2)
    assert pong.fields["token"] == 0xCAFEF00D
    # handled after the last request byte, before the reply left (us since boot at cycle 0)
    t_ping = pong.fields["uptime_us"] * HZ // 1_000_000
    assert start - 2 * 1840 * 13 < t_ping < board.now
    f = info.fields
    assert (f["protocol_major"], f["protocol_minor"]) == (PROTOCOL_MAJOR, PROTOCOL_MINOR) == (1, 1)
    assert (f["fw_major"], f["fw_minor"], f["fw_patch"]) == (1, 0, 0)
    assert (f["clock_hz"], f["step_us"], f["device_id"]) == (HZ, 2000, 0x4F505753)
    assert f["uptime_us"] >= pong.fields["uptime_us"]


def test_set_config_takes_effect_now_except_boot_parameters() -> None:
    board = Board({"bias_time_ms": 0, "stream_divider": 1})
    board.run_ms(3)
    step = PARAMS_BY_NAME["step_us"]
    div = PARAMS_BY_NAME["stream_divider"]
    board.request("set_config", {"param_id": step.id, "value": 5000}, 1, scaled=False)
    board.request("set_config", {"param_id": div.id, "value": 4}, 2, scaled=False)
    board.request("get_info", {}, 3)
    board.run_ms(2)
    n0 = len(board.poses())
    board.run_ms(40)
    assert board.reply_to(1).fields["value"] == 5000  # stored at once
    assert board.reply_to(3).fields["step_us"] == 1000  # but ΔT changes only at the next boot
    assert 9 <= len(board.poses()) - n0 <= 11  # every 4th step of 1 ms: the divider is live
    assert board.poses()[-1].fields["status"] & StatusFlag.CONFIG_UNSAVED
    seqs = [p.fields["pose_seq"] for p in board.poses()]
    assert seqs == list(range(len(seqs)))  # +1 per streamed pose: no gap without a loss


def test_set_stream_content_and_stop() -> None:
    board = Board({"bias_time_ms": 0})
    board.run_ms(3)
    board.request("set_stream", {"divider": 2, "content": 7}, 1)
    board.run_ms(1)
    start = len(board.frames)
    board.run_ms(10)
    kinds = [
        (f.type, f.fields["pose_seq"]) for _t, f in board.frames[start:] if "pose_seq" in f.fields
    ]
    poses = [s for k, s in kinds if k == "pose"]
    assert len(poses) == 5
    for s in poses:  # the group of a step, in order, with one pose_seq
        i = kinds.index(("pose", s))
        assert kinds[i : i + 3] == [("pose", s), ("velocity", s), ("raw", s)]
    board.request("set_stream", {"divider": 0, "content": 1}, 2)
    board.run_ms(3)
    n = len(board.poses())
    board.run_ms(20)
    assert len(board.poses()) == n and board.reply_to(2).type == "ack"


def test_reset_defaults_and_reboot() -> None:
    board = Board({"bias_time_ms": 100, "k_x": KX.default + 1000})
    board.run_ms(3)
    board.request("reset", {"kind": int(ResetKind.DEFAULTS)}, 1)
    board.request("get_config", {"param_id": KX.id}, 2)
    board.run_ms(3)
    assert board.reply_to(2).fields["value"] == KX.default
    assert board.fw.store.unsaved  # the defaults are in RAM only
    seq_before = board.poses()[-1].fields["pose_seq"]
    board.request("reset", {"kind": int(ResetKind.REBOOT)}, 3)
    board.run_ms(5)
    board.request("get_config", {"param_id": KX.id}, 4)
    board.run_ms(5)
    assert board.reply_to(3).type == "ack"
    ack_at = next(i for i, (_t, f) in enumerate(board.frames) if f.fields.get("req_seq") == 3)
    after = [f for _t, f in board.frames[ack_at:] if f.type == "pose"]
    assert after[0].fields["pose_seq"] == 0  # the new boot's stream starts afresh after the ACK
    assert after[0].fields["status"] & 3 in (DeviceState.BOOT, DeviceState.BIAS_ESTIMATION)
    assert seq_before > 0 and board.fw.reboots == 1
    assert board.reply_to(4).fields["value"] == KX.default + 1000  # flash loaded again


def test_requests_over_the_can_tunnel() -> None:
    board = Board({"bias_time_ms": 0}, options=BoardOptions(link=Link.CAN))
    board.run_ms(3)
    board.request("ping", {"token": 77}, 5)
    board.request("get_config", {"param_id": 99}, 6)
    board.run_ms(5)
    assert board.reply_to(5).fields["token"] == 77
    assert board.reply_to(6).fields["error"] == ErrorCode.UNKNOWN_PARAM
    tunnel = [f for _t, f in board.can_frames if f.can_id == 0x108]
    assert tunnel and all(1 <= len(f.data) <= 8 for f in tunnel)
    assert board.can_poses and not board.serial_bytes  # the stream is on CAN only


@settings(max_examples=40, deadline=None)
@example(frames=[(_RESET, _REBOOT), (0, b"")])  # a restart drops what is queued behind it
@example(frames=[(_RESET, _REBOOT), (0x46, b"")])
@given(
    st.lists(
        st.tuples(
            st.one_of(st.integers(0x40, 0x4A), st.integers(0, 255)),
            st.binary(max_size=16),
        ),
        min_size=1,
        max_size=6,
    )
)
def test_any_crc_valid_frame_is_answered_or_ignored_never_a_crash(
    frames: list[tuple[int, bytes]],
) -> None:
    board = Board({"bias_time_ms": 0}, gyro=False, layout=FlashLayout(page_bytes=1024))
    board.run_ms(2)
    expect = []
    for seq, (type_id, payload) in enumerate(frames):
        board.send(encode_raw_payload(type_id, payload, seq))
        if type_id >= 0x40:
            expect.append(seq)
    board.run_ms(40)  # long enough for a save_config on the small flash pages
    got = sorted(f.fields["req_seq"] for f in board.replies())
    reboot = next(
        (seq for seq, (t, p) in enumerate(frames) if t == _RESET and p[:1] == _REBOOT), None
    )
    if reboot is None:
        assert got == expect  # one reply for every request-range frame, none for the others
        assert board.fw.counters.not_requests == len(frames) - len(expect)
    else:
        # `reset REBOOT` restarts once its ACK has left: every request up to it is answered;
        # those still queued behind it go with the restart (and the counters start afresh).
        upto = [seq for seq in expect if seq <= reboot]
        assert got[: len(upto)] == upto and got == expect[: len(got)]
    assert board.mcu.halted is None


def test_the_refusal_checks_are_pure_and_in_the_documented_order() -> None:
    """PROTOCOL.md §6: set_config checks the id, a running save, the range, the choices."""
    from firmware_model.firmware._commands import check_reset, check_set_config, check_set_stream

    k_x, mode = PARAMS_BY_NAME["k_x"], PARAMS_BY_NAME["integration"]
    assert check_set_config(None, 999, 0, True) == (ErrorCode.UNKNOWN_PARAM, 999)
    assert check_set_config(k_x, k_x.id, 0, True) == (ErrorCode.BUSY, k_x.id)
    assert check_set_config(k_x, k_x.id, 0, False) == (ErrorCode.OUT_OF_RANGE, k_x.id)
    assert check_set_config(mode, mode.id, 1, False) is None
    dir_x = PARAMS_BY_NAME["dir_x"]
    assert check_set_config(dir_x, dir_x.id, 0, False) == (ErrorCode.BAD_VALUE, dir_x.id)
    assert check_set_stream(0, 1, False) is None and check_set_stream(1000, 7, False) is None
    assert check_set_stream(1001, 1, False) == (ErrorCode.OUT_OF_RANGE, 22)
    assert check_set_stream(1, 0, False) == (ErrorCode.OUT_OF_RANGE, 23)
    assert check_set_stream(1, 1, True) == (ErrorCode.BUSY, 0)
    assert check_reset(4, False, 100) == (ErrorCode.BAD_VALUE, 0)
    assert check_reset(int(ResetKind.BIAS), True, 0) == (ErrorCode.BAD_STATE, 20)
    assert check_reset(int(ResetKind.BIAS), True, 100) is None  # served while saving
    assert check_reset(int(ResetKind.REBOOT), True, 100) == (ErrorCode.BUSY, 0)
    assert check_reset(int(ResetKind.POSE), True, 0) is None
