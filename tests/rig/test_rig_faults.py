"""Faults through the whole rig: bad gyro frames from the world, power cuts, watchdog resets."""

from __future__ import annotations

from rig_helpers import run

from firmware_model.mcu import Irq
from firmware_model.rig import Rig
from protocol import PARAMS_BY_NAME, DeviceState, StatusFlag, StreamDecoder, encode

OMEGA = 2.0  # rad/s


def test_bad_gyro_frames_are_counted_flagged_and_never_integrated() -> None:
    rig = Rig("idle", "ideal", 7, decoder="timer", config={"bias_time_ms": 50})
    run(rig, 0.2)
    rig.command(0.0, 0.0, OMEGA)  # spin in place at a steady rate
    r = run(rig, 0.6)
    faults = [("crc", 3), ("drop", 2), ("stuck", 2), ("status", 2)]
    for kind, count in faults:
        rig.inject_gyro_fault(kind, count)
        r2 = run(rig, 0.05)
        r.poses += r2.poses
    rig.inject_gyro_fault("stop")
    r2 = run(rig, 0.05)
    r.poses += r2.poses
    rig.inject_gyro_fault("resume")
    r2 = run(rig, 0.3)
    r.poses += r2.poses
    rig.command(0.0, 0.0, 0.0)
    r2 = run(rig, 0.5)
    r.poses += r2.poses
    r.end_truth = r2.end_truth
    g = rig.firmware_counters()["gyro"]
    assert (g["crc_errors"], g["stuck"], g["status_errors"]) == (3, 2, 2)
    assert g["frames_bad"] == 7 and g["seq_gaps"] >= 2
    seen = 0
    for p in r.poses:
        seen |= p[4]
    for flag in ("GYRO_FRAME_BAD", "GYRO_SEQ_GAP", "GYRO_STATUS", "GYRO_TIMEOUT"):
        assert seen & StatusFlag[flag], flag
    states = [p[4] & 3 for p in r.poses]
    assert DeviceState.FAULT in states and states[-1] == DeviceState.READY
    # Independently: the heading misses exactly the rotation of the frames that were never
    # integrated: 3 + 2 + 2 + 2 refused or missing frames and the 50 ms of silence, each
    # frame 1 ms of the steady spin.
    missing = (3 + 2 + 2 + 2 + 50) * OMEGA * 1e-3
    assert abs(r.final_heading_error_rad() + missing) < 1e-5


def test_power_cut_and_restart_keep_the_saved_configuration() -> None:
    rig = Rig("idle", "ideal", 1, config={"bias_time_ms": 50})
    run(rig, 0.1)
    kx = PARAMS_BY_NAME["k_x"]
    rig.host_send(
        encode("set_config", {"param_id": kx.id, "value": kx.to_raw(1.0001)}, 1, scaled=False)
    )
    rig.request("save_config", {}, seq=2)
    r = run(rig, 0.4)  # 250 ms erase + programming
    dec = StreamDecoder()
    replies = [f for f in dec.feed(bytes(r.serial)) if f.type in ("ack", "nack")]
    assert [(f.type, f.fields["req_seq"]) for f in replies] == [("ack", 2)]
    cut = rig.now + rig.cycles("0.0123")
    rig.power_cut(cut, restart_at=cut + rig.cycles("0.2"))
    r = run(rig, 0.1)
    assert not rig.powered and rig.stats().resets == [(cut, "power cut")]
    assert rig.host_write(encode("ping", {"token": 1}, 3)) is False  # nobody listens
    r = run(rig, 0.3)
    assert rig.powered and rig.mcu_offset >= cut + rig.cycles("0.2")
    assert rig.mcu_offset % rig.cycles("0.001") == 0  # powered on at a gyro sample instant
    assert r.poses[0][5] == 0  # a new boot streams from pose_seq 0
    assert rig.firmware.store.ram[kx.id] == kx.to_raw(1.0001)
    assert not rig.firmware.store.defaults
    assert rig.stats().powered_cycles < rig.now  # the time off is not counted as powered


def test_a_watchdog_reset_restarts_the_board() -> None:
    rig = Rig("idle", "ideal", 1, config={"bias_time_ms": 50})
    run(rig, 0.05)
    # A firmware whose background handler hangs never reloads the watchdog.
    rig.mcu.nvic.set_handler(Irq.PENDSV, lambda: 20, 15)
    r = run(rig, 0.5)
    resets = rig.stats().resets
    assert [why for _c, why in resets] == ["IWDG reset"]
    at = resets[0][0]
    # reloaded last at the boot (the first housekeeping run at 50 ms never happened):
    assert rig.cycles("0.24") < at < rig.cycles("0.27")
    seqs = [p[5] for p in r.poses]
    assert 0 in seqs[1:] and rig.powered  # it came back and streams again
