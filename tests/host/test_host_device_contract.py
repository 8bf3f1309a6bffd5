"""Device contract tests: the same behaviour on every link (pty, TCP, virtual CAN, slcan).

Tests taking ``bench`` also run against ``OPWS_CONTRACT_URL`` (see conftest); tests taking
``fake_bench`` need the fake board's fault injection.
"""

from __future__ import annotations

import asyncio
import itertools
import math
import time
from collections.abc import Callable

import pytest
from host_bench import Bench, sent_window, start_fake

import host
from protocol import PROTOCOL_MAJOR, DeviceState, ErrorCode, StatusFlag
from protocol.catalogue import PARAMS_BY_NAME


def _collect(dev: host.Device, n: int, timeout: float = 3.0) -> list[host.Pose]:
    with dev.poses(timeout=timeout) as sub:
        return [sub.get() for _ in range(n)]


def _first(
    sub: host.PoseSubscription[host.Pose], pred: Callable[[host.Pose], bool], limit: int = 2000
) -> host.Pose:
    for _ in range(limit):
        pose = sub.get()
        if pred(pose):
            return pose
    raise AssertionError(f"no pose matched within {limit} poses")


def test_handshake_reports_a_compatible_device(bench: Bench) -> None:
    with host.Device(bench.url) as dev:
        assert dev.info is not None
        assert dev.info.protocol_major == PROTOCOL_MAJOR
        assert dev.info.step_us > 0 and dev.info.clock_hz > 0
        assert dev.connected
        if bench.fake is not None:
            assert dev.info.firmware_version == "0.9.1"
            assert dev.info.device_id == bench.fake.DEVICE_ID
    assert dev.closed and not dev.connected


def test_without_the_handshake_get_info_fills_info(bench: Bench) -> None:
    """``handshake=False`` opens the link without asking anything; ``get_info()`` then gives
    what the handshake would have (the docstring's promise)."""
    with host.Device(bench.url, handshake=False) as dev:
        assert dev.info is None
        info = dev.get_info()
        assert dev.info == info and info.protocol_major == PROTOCOL_MAJOR and info.step_us > 0


def test_stream_is_continuous_and_in_si_units(bench: Bench) -> None:
    with host.Device(bench.url) as dev:
        divider = int(dev.get_config_raw("stream_divider"))
        with dev.poses(timeout=3.0) as sub:
            poses = sent_window(sub, 40, bench.fake)
        stats = dev.stats()
    assert dev.info is not None
    seqs = [p.seq for p in poses]
    assert {b - a for a, b in itertools.pairwise(seqs)} == {1}, f"sequence not continuous: {seqs}"
    stride = divider  # steps between two streamed poses
    times = [p.t_device_us for p in poses]
    assert {b - a for a, b in itertools.pairwise(times)} == {stride * dev.info.step_us}
    assert all(b.t_host_s >= a.t_host_s for a, b in itertools.pairwise(poses))
    assert all(-math.pi <= p.heading_rad <= math.pi for p in poses)
    assert stats.poses >= 40 and stats.crc_errors == 0 and stats.duplicates == 0
    if bench.fake is not None:
        # The fake drives a circle at 0.5 m/s: successive positions are 0.5 m/s * dt apart.
        dt = stride * dev.info.step_us * 1e-6
        for a, b in itertools.pairwise(poses):
            assert math.hypot(b.x_m - a.x_m, b.y_m - a.y_m) == pytest.approx(0.5 * dt, abs=3e-6)


def test_commands_round_trip(bench: Bench) -> None:
    with host.Device(bench.url) as dev:
        rtt = dev.ping()
        assert rtt > 0 and dev.stats().last_rtt_s == rtt
        k_x = PARAMS_BY_NAME["k_x"]
        before = dev.get_config("k_x")
        assert isinstance(before, float)
        now = dev.set_config("k_x", 1.25)
        assert now == pytest.approx(1.25, abs=k_x.scale)  # type: ignore[arg-type]
        assert dev.get_config_raw("k_x") == round(1.25 / k_x.scale)  # type: ignore[operator]
        assert dev.get_config("integration") in ("euler", "midpoint", "exact")
        dev.set_config("k_x", before)
        with dev.poses(timeout=2.0) as sub:
            dev.set_pose(1.5, -2.0, 0.25)
            pose = _first(sub, lambda p: bool(p.flags & StatusFlag.POSE_SET))
        assert pose.x_m == pytest.approx(1.5, abs=0.01)
        assert pose.y_m == pytest.approx(-2.0, abs=0.01)
        assert pose.heading_rad == pytest.approx(0.25, abs=0.02)
        dev.reset("pose")
        if bench.fake is not None:
            dev.save_config()
            assert bench.fake.saved == bench.fake.config


def test_device_range_error_is_a_typed_nack(bench: Bench) -> None:
    """Bypass the local check: the device itself refuses an out-of-range value."""
    with host.Device(bench.url) as dev:
        pid = PARAMS_BY_NAME["k_x"].id
        with pytest.raises(host.NackError) as info:
            dev.request("set_config", {"param_id": pid, "value": 0}, param_id=pid)
    err = info.value
    assert err.code is ErrorCode.OUT_OF_RANGE and err.code_name == "OUT_OF_RANGE"
    assert err.param_id == pid
    assert "OUT_OF_RANGE" in str(err) and "k_x" in str(err)
    assert isinstance(err, host.DeviceError) and isinstance(err, host.errors.OpwsError)


def test_local_range_check_sends_nothing(fake_bench: Bench) -> None:
    assert fake_bench.fake is not None
    with host.Device(fake_bench.url) as dev:
        with pytest.raises(ValueError, match=r"0\.5\.\.1\.5"):
            dev.set_config("k_x", 2.0)
        with pytest.raises(host.errors.OpwsError, match="unknown parameter"):
            dev.set_config("no_such", 1)
    assert fake_bench.fake.wait_requests("set_config", 1, timeout=0.05) == []


def test_nack_of_any_request_raises_with_the_code_name(fake_bench: Bench) -> None:
    fake = fake_bench.fake
    assert fake is not None
    with host.Device(fake_bench.url) as dev:
        fake.faults.nacks["set_pose"] = (int(ErrorCode.BAD_STATE), 0)
        with pytest.raises(host.NackError, match="BAD_STATE") as info:
            dev.set_pose(0.0, 0.0, 0.0)
        assert info.value.code is ErrorCode.BAD_STATE
        fake.faults.nacks["save_config"] = (int(ErrorCode.FLASH_ERROR), 0)
        with pytest.raises(host.NackError, match="FLASH_ERROR"):
            dev.save_config()


def test_busy_is_retried(fake_bench: Bench) -> None:
    fake = fake_bench.fake
    assert fake is not None
    with host.Device(fake_bench.url) as dev:
        fake.faults.nacks["save_config"] = (int(ErrorCode.BUSY), 0)
        dev.save_config()
    assert len(fake.wait_requests("save_config", 2)) == 2


def test_timeout_after_the_configured_retries(fake_bench: Bench) -> None:
    fake = fake_bench.fake
    assert fake is not None
    with host.Device(fake_bench.url, timeout=0.05, retries=2) as dev:
        fake.faults.ignore_requests = 1000
        with pytest.raises(host.DeviceTimeoutError, match="3 attempts") as info:
            dev.ping()
        assert isinstance(info.value, TimeoutError)
    assert len(fake.wait_requests("ping", 4, timeout=0.2)) == 1 + 3  # handshake ping + 3


def test_a_lost_request_is_answered_on_retry(fake_bench: Bench) -> None:
    fake = fake_bench.fake
    assert fake is not None
    with host.Device(fake_bench.url, timeout=0.1, retries=2) as dev:
        fake.faults.ignore_requests = 1
        assert dev.get_config("step_us") == 1000


def _settled(value: Callable[[], int], quiet_s: float = 0.3, limit_s: float = 3.0) -> int:
    """``value()`` once it has not changed for ``quiet_s`` (the fake acts on its own thread)."""
    last, since = value(), time.monotonic()
    deadline = since + limit_s
    while time.monotonic() < deadline:
        time.sleep(0.02)
        now = value()
        if now != last:
            last, since = now, time.monotonic()
        elif time.monotonic() - since >= quiet_s:
            break
    return last


def test_a_reboot_whose_ack_is_lost_reboots_once(fake_bench: Bench) -> None:
    """PROTOCOL.md section 6: a reset may not be resent blindly; the host asks the device
    whether the first took effect (its time began again) instead."""
    fake = fake_bench.fake
    assert fake is not None
    with host.Device(fake_bench.url, timeout=0.5, retries=2) as dev:
        time.sleep(0.3)  # device time well past a reply's time
        boots = fake.boots
        fake.faults.lose["reset"] = 1  # the reboot is carried out, its ACK lost
        dev.reset("reboot")
        assert _settled(lambda: fake.boots) == boots + 1, "rebooted twice"
        assert len(fake.wait_requests("reset", 1)) == 1
        assert dev.ping() > 0


def test_a_lost_reset_request_is_sent_again(fake_bench: Bench) -> None:
    fake = fake_bench.fake
    assert fake is not None
    with host.Device(fake_bench.url, timeout=0.5, retries=2) as dev:
        time.sleep(0.05)
        boots = fake.boots
        fake.faults.ignore["reset"] = 1  # the first reset never arrives: nothing happened
        dev.reset("reboot")
        assert _settled(lambda: fake.boots) == boots + 1
        assert len(fake.wait_requests("reset", 2)) == 2


@pytest.mark.parametrize("kind", ["pose", "defaults"])
def test_a_reset_whose_ack_is_lost_is_not_repeated(fake_bench: Bench, kind: str) -> None:
    fake = fake_bench.fake
    assert fake is not None
    with host.Device(fake_bench.url, timeout=0.5, retries=2) as dev:
        dev.set_config("k_x", 1.01)
        fake.faults.lose["reset"] = 1
        dev.reset(kind)  # POSE_SET in the stream / every parameter at its default
        assert _settled(lambda: len(fake.wait_requests("reset", 1, timeout=0.0))) == 1


def test_a_reset_with_no_reply_and_no_sign_of_it_is_a_timeout(fake_bench: Bench) -> None:
    fake = fake_bench.fake
    assert fake is not None
    with host.Device(fake_bench.url, timeout=0.3, retries=1) as dev:
        fake.faults.ignore["reset"] = 2  # both resets lost, the questions answered
        with pytest.raises(host.DeviceTimeoutError, match="no sign of it"):
            dev.reset("pose")
    assert len(fake.wait_requests("reset", 2)) == 2


def test_late_reply_of_a_first_attempt_completes_the_call(fake_bench: Bench) -> None:
    fake = fake_bench.fake
    assert fake is not None
    with host.Device(fake_bench.url, timeout=0.08, retries=3) as dev:
        fake.faults.reply_delay_s = 0.12
        dev.ping()
        fake.faults.reply_delay_s = 0.0
        time.sleep(0.15)  # let the duplicate replies of later attempts arrive
        assert dev.ping() > 0
        assert dev.stats().unmatched_replies >= 1


@pytest.mark.parametrize("kind", ["pty", "can-virtual"])
def test_command_sent_while_booting_is_answered(kind: str) -> None:
    """The device is silent for a while after the port opens, then still booting."""
    fake = start_fake(kind, boot_s=0.4, bias_s=0.3)
    fake.faults.silent_until = time.monotonic() + 0.15
    try:
        with host.Device(fake.url, timeout=0.1, retries=4) as dev:
            assert dev.info is not None and dev.info.state is not DeviceState.READY
            with dev.poses(timeout=2.0) as sub:
                dev.set_pose(0.75, 0.5, -1.0)  # before READY: accepted and applied
                marked = _first(sub, lambda p: bool(p.flags & StatusFlag.POSE_SET))
                ready = _first(sub, lambda p: p.ready)
            assert marked.x_m == pytest.approx(0.75, abs=0.01)
            assert marked.state in (DeviceState.BOOT, DeviceState.BIAS_ESTIMATION)
            assert ready.seq > marked.seq
    finally:
        fake.stop()


def test_incompatible_major_version_is_refused(fake_bench: Bench) -> None:
    fake = fake_bench.fake
    assert fake is not None
    fake.faults.protocol_major = PROTOCOL_MAJOR + 1
    with pytest.raises(host.IncompatibleDeviceError, match=f"protocol {PROTOCOL_MAJOR + 1}\\."):
        host.Device(fake_bench.url)


def test_velocity_and_raw_are_attached_to_their_pose(bench: Bench) -> None:
    with host.Device(bench.url) as dev:
        divider = int(dev.get_config_raw("stream_divider")) or 1
        content = int(dev.get_config_raw("stream_content"))
        dev.set_stream(divider, ["pose", "velocity", "raw"])
        try:
            with dev.poses(timeout=2.0) as sub:
                # Poses in flight while the content changed may lack the new parts.
                _first(sub, lambda p: p.velocity is not None and p.raw is not None)
                incomplete = dev.stats().incomplete
                poses = [sub.get() for _ in range(20)]
            assert dev.stats().incomplete == incomplete or bench.fake is None
        finally:
            dev.set_stream(divider, content)
    for p in poses:
        assert p.velocity is not None and p.velocity.frame == "field"
        assert p.raw is not None and p.raw.count_x is not None
        body = p.velocity_body
        assert body is not None and body.frame == "body"
        # Independent rotation: the body-frame vector has the same length and turns by -heading.
        assert math.hypot(body.vx_mps, body.vy_mps) == pytest.approx(
            math.hypot(p.velocity.vx_mps, p.velocity.vy_mps), abs=1e-9
        )
        field_angle = math.atan2(p.velocity.vy_mps, p.velocity.vx_mps)
        body_angle = math.atan2(body.vy_mps, body.vx_mps)
        assert math.remainder(field_angle - p.heading_rad - body_angle, 2 * math.pi) == (
            pytest.approx(0.0, abs=1e-9)
        )
    if bench.fake is not None:
        # The fake drives straight ahead in the body frame at 0.5 m/s, turning at 0.5 rad/s.
        resolution = 1e-3 if bench.is_can else 1e-6
        for p in poses:
            assert p.velocity is not None and p.velocity_body is not None
            assert p.velocity_body.vx_mps == pytest.approx(0.5, abs=2 * resolution + 1e-5)
            assert p.velocity_body.vy_mps == pytest.approx(0.0, abs=2 * resolution + 1e-5)
            assert p.velocity.omega_radps == pytest.approx(0.5, abs=resolution)
        counts = [p.raw.count_x for p in poses if p.raw is not None]
        assert counts == sorted(counts)


def test_duplicated_and_swapped_poses_are_never_delivered(fake_bench: Bench) -> None:
    fake = fake_bench.fake
    assert fake is not None
    with host.Device(fake_bench.url) as dev:
        with dev.poses(timeout=2.0) as sub:
            next(sub)
            fake.faults.duplicate_poses = 5
            fake.faults.swap_next = True
            # A host behind its stream on a loaded machine still holds poses sent before the
            # faults: read on until the duplicates have come (or 2000 poses), then 20 more.
            poses = [sub.get()]
            while dev.stats().duplicates < 5 + 1 and len(poses) < 2000:
                poses.append(sub.get())
            poses += [sub.get() for _ in range(20)]
        stats = dev.stats()
    seqs = [p.seq for p in poses]
    assert seqs == sorted(set(seqs)), "a pose was duplicated or reordered"
    assert stats.duplicates >= 5 + 1


def test_dropped_poses_are_counted_by_sequence_gap(fake_bench: Bench) -> None:
    fake = fake_bench.fake
    assert fake is not None
    with host.Device(fake_bench.url) as dev:
        with dev.poses(timeout=2.0) as sub:
            first = next(sub)
            fake.faults.drop_poses = 7
            poses = [first] + [sub.get() for _ in range(20)]
        stats = dev.stats()
    gaps = [p.lost_before for p in poses if p.lost_before]
    # A fake starved by a loaded machine skips poses of its own (fake.unsent_seqs): the host
    # counts those too, and nothing else.
    unsent = set(fake.unsent_seqs)
    in_window = {s for s in unsent if poses[0].seq < s < poses[-1].seq}
    assert sum(gaps) == 7 + len(in_window), (gaps, sorted(in_window))
    if not in_window:
        assert gaps == [7]
    assert fake.poses_dropped == 7
    assert 7 <= stats.poses_lost <= 7 + len(unsent)


def test_latest_callbacks_and_stats(bench: Bench) -> None:
    seen: list[host.Pose] = []
    with host.Device(bench.url) as dev:
        dev.add_callback(seen.append)
        dev.add_callback(lambda pose: 1 / 0)  # a broken callback must not stop the stream
        poses = _collect(dev, 10)
        latest = dev.latest()
        stats = dev.stats()
    assert latest is not None and latest.seq >= poses[-1].seq
    assert {p.seq for p in poses} <= {p.seq for p in seen}
    assert stats.callback_errors >= 10
    assert stats.rate_hz > 0 and stats.last_pose_age_s is not None
    assert dev.latest(max_age_s=0.0) is None


def test_clock_mapping_brackets_the_receive_times(bench: Bench) -> None:
    with host.Device(bench.url) as dev:
        poses = _collect(dev, 60)
        est = dev.clock
    assert est is not None and est.samples >= 60
    delays = [p.t_host_s - est.to_host_s(p.t_device_s) for p in poses]
    # The envelope lies below every receive time (delays are >= 0) and close under it: near
    # the least delayed poses (a pose the machine delayed lies above it, whatever the delay,
    # and cannot pull it; the first poses may be a stale backlog read after the port opened).
    assert min(delays) >= -1e-6, min(delays)
    assert min(delays) < 0.1, f"the envelope lies {min(delays)} s under every receive time"


def test_async_iteration(bench: Bench) -> None:
    async def take(dev: host.Device, n: int) -> list[host.Pose]:
        out = []
        async for pose in dev.poses(timeout=2.0):
            out.append(pose)
            if len(out) == n:
                break
        return out

    with host.Device(bench.url) as dev:
        poses = asyncio.run(take(dev, 15))
    seqs = [p.seq for p in poses]
    assert len(seqs) == 15 and seqs == sorted(set(seqs))


def test_iteration_ends_when_the_device_closes(bench: Bench) -> None:
    dev = host.Device(bench.url)
    sub = dev.poses(timeout=2.0)
    next(sub)
    dev.close()
    dev.close()  # idempotent
    assert list(sub) == [] or all(isinstance(p, host.Pose) for p in sub)
    with pytest.raises(StopIteration):
        next(sub)
    with pytest.raises(host.TransportError):
        dev.ping()


def test_async_device_commands_and_stream(bench: Bench) -> None:
    async def session() -> tuple[float, list[host.Pose], object]:
        async with await host.AsyncDevice.open(bench.url) as dev:
            rtt = await dev.ping()
            value = await dev.get_config("step_us")
            poses = []
            async for pose in dev.poses(timeout=2.0):
                poses.append(pose)
                if len(poses) == 5:
                    break
            return rtt, poses, value

    rtt, poses, step = asyncio.run(session())
    assert rtt > 0 and len(poses) == 5 and isinstance(step, int) and step > 0


def test_reboot_restarts_counting_without_loss_or_duplicates(fake_bench: Bench) -> None:
    with host.Device(fake_bench.url) as dev:
        with dev.poses(timeout=2.0) as sub:
            before = [sub.get() for _ in range(5)]
            dev.reset("reboot")
            after = _first(sub, lambda p: p.seq < before[-1].seq)  # counting began again
            more = [sub.get() for _ in range(5)]
        stats = dev.stats()
    assert after.t_device_us < before[-1].t_device_us
    seqs = [after.seq] + [p.seq for p in more]
    assert seqs == sorted(set(seqs))
    fake = fake_bench.fake
    assert fake is not None
    # The host's losses are the device's own (none, unless a loaded machine starved the fake).
    assert stats.poses_lost <= len(fake.unsent_seqs) and stats.duplicates == 0


@pytest.mark.parametrize("base", [0x300, 0x2F9], ids=["aligned", "unaligned"])
def test_can_base_identifier_from_the_url(base: int) -> None:
    """Any base works (PROTOCOL.md §9); one not a multiple of 16 straddles two filter blocks."""
    from fakedevice import FakeDevice, VirtualCanLink

    fake = FakeDevice(VirtualCanLink(base=base), base=base, rate_hz=200)
    try:
        assert fake.url.endswith(f"?base=0x{base:X}")
        with host.Device(fake.url) as dev:
            poses = _collect(dev, 5)
        assert len(poses) == 5
        with pytest.raises(host.DeviceTimeoutError):  # the default base hears nothing
            host.Device(fake.url.split("?")[0], timeout=0.05, retries=0)
    finally:
        fake.stop()


def test_stream_contract_on_every_source(stream_bench: Bench) -> None:
    """Live links and a replayed capture give the same kind of stream."""
    with host.Device(stream_bench.url) as dev:
        with dev.poses(timeout=3.0) as sub:
            poses = sent_window(sub, 40, stream_bench.fake)
        stats = dev.stats()
    seqs = [p.seq for p in poses]
    assert {b - a for a, b in itertools.pairwise(seqs)} == {1}, f"not continuous: {seqs}"
    steps = {b.t_device_us - a.t_device_us for a, b in itertools.pairwise(poses)}
    assert len(steps) == 1 and min(steps) > 0
    # Every loss the host counted is one the device made (none, unless a loaded machine
    # starved the fake: then at most the poses it did not send).
    unsent = len(stream_bench.fake.unsent_seqs) if stream_bench.fake is not None else 0
    assert stats.duplicates == 0 and stats.poses_lost <= unsent and stats.crc_errors == 0
    assert all(p.state in DeviceState for p in poses)


def test_a_silent_stream_times_out_the_iterator(bench: Bench) -> None:
    # What is judged is the iterator's 0.2 s; the requests around it may wait as long as a
    # device behind a loaded machine's port takes (an in-process fake left a ping 3 x 0.5 s).
    with host.Device(bench.url, timeout=5.0) as dev:
        divider = int(dev.get_config_raw("stream_divider")) or 1
        content = int(dev.get_config_raw("stream_content"))
        dev.set_stream(0, content)  # stream off: the device still answers
        try:
            time.sleep(0.05)  # let poses already in flight arrive
            with dev.poses(timeout=0.2) as sub, pytest.raises(host.DeviceTimeoutError) as info:
                sub.get()
            assert isinstance(info.value, TimeoutError)
            assert dev.ping() > 0
        finally:
            dev.set_stream(divider, content)
        assert dev.wait_pose(timeout=2.0).seq > 0
