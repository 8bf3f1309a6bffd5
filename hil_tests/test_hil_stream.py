"""Poses arrive at the configured rate with continuous sequence numbers, on every link."""

from __future__ import annotations

import pytest
from hilbench import HostSession, Scoreboard, expected_rate_hz, score_continuity, score_rate

pytestmark = pytest.mark.hil


def test_poses_arrive_at_the_configured_rate_with_continuous_sequence(
    session: HostSession,
) -> None:
    dev, monitor = session.dev, session.monitor
    monitor.wait_ready()
    assert dev.info is not None
    rate_hz = expected_rate_hz(dev.info.step_us, int(dev.get_config("stream_divider")))
    poses = monitor.wait_span(2.0, since=monitor.count)
    sb = Scoreboard(f"stream on {session.board.link}")
    score_continuity(sb, poses)
    sb.check(score_rate(sb, poses, rate_hz) >= 2, "rate: fewer than 2 simulated seconds")
    stats = dev.stats()
    sb.equal(stats.poses_lost, 0, "poses lost since the device opened")
    sb.equal(stats.duplicates, 0, "duplicates")
    sb.equal(stats.decoder_faults, 0, "decoder faults")
    sb.equal(stats.internal_errors, 0, "host internal errors")
    sb.assert_clean()
