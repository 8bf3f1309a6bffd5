"""A port that vanishes mid-stream: reported, reconnected, the gap counted, nothing repeated."""

from __future__ import annotations

import time

import pytest
from host_bench import VANISHING_LINKS, start_fake

import host


@pytest.mark.parametrize("kind", VANISHING_LINKS)
def test_vanished_port_is_reconnected_and_the_gap_reported(kind: str) -> None:
    fake = start_fake(kind)
    try:
        dev = host.Device(fake.url, backoff_s=(0.02, 0.1))
        try:
            items: list[host.Pose | host.LinkEvent] = []
            with dev.poses(timeout=5.0, events=True) as sub:
                while sum(isinstance(i, host.Pose) for i in items) < 20:
                    items.append(sub.get())
                fake.vanish()
                time.sleep(0.25)  # the port is gone; the board keeps counting steps
                fake.restore()
                after = 0
                while after < 20:
                    item = sub.get()
                    items.append(item)
                    if isinstance(item, host.Pose) and any(
                        isinstance(i, host.LinkEvent) and i.kind == "resumed" for i in items
                    ):
                        after += 1
            stats = dev.stats()
            assert dev.ping() > 0  # commands work again
        finally:
            dev.close()
    finally:
        fake.stop()

    kinds = [i.kind for i in items if isinstance(i, host.LinkEvent)]
    assert kinds == ["disconnected", "reconnected", "resumed"]
    poses = [i for i in items if isinstance(i, host.Pose)]
    seqs = [p.seq for p in poses]
    assert seqs == sorted(set(seqs)), "a pose was duplicated or reordered"
    # Independent count: pose_seq is +1 per streamed pose, so every number between the first
    # and last pose delivered that is missing was lost, and exactly those were reported.
    expected = set(range(seqs[0], seqs[-1] + 1))
    missing = len(expected - set(seqs))
    assert missing > 0
    assert sum(p.lost_before for p in poses) == missing
    resumed = next(i for i in items if isinstance(i, host.LinkEvent) and i.kind == "resumed")
    first_after = items[items.index(resumed) + 1]  # the event comes just before its pose
    assert isinstance(first_after, host.Pose)
    assert resumed.poses_lost == first_after.lost_before > 0
    assert resumed.down_s >= 0.2
    assert stats.disconnects == 1 and stats.reconnects == 1
    assert stats.poses_lost == missing


def test_without_reconnect_the_iterator_raises_link_lost() -> None:
    fake = start_fake("pty")
    try:
        with host.Device(fake.url, reconnect=False) as dev:
            with dev.poses(timeout=2.0) as sub:
                next(sub)
                fake.vanish()
                with pytest.raises(host.LinkLostError):
                    while True:
                        sub.get()
            with pytest.raises(host.LinkLostError):
                next(iter(dev.poses(timeout=1.0)))
            with pytest.raises(host.TransportError):
                dev.ping()
    finally:
        fake.stop()


def test_close_during_reconnection_stops_the_reader() -> None:
    fake = start_fake("tcp")
    try:
        dev = host.Device(fake.url, backoff_s=(0.02, 0.05))
        fake.vanish()
        deadline = time.monotonic() + 2
        while dev.connected and time.monotonic() < deadline:
            time.sleep(0.01)
        assert not dev.connected
        dev.close()  # the autouse fixture checks the reader thread is gone
    finally:
        fake.stop()


def test_missing_port_is_a_port_open_error(tmp_path: object) -> None:
    with pytest.raises(host.PortOpenError, match="cannot open"):
        host.Device("/dev/opws-no-such-port")
    with pytest.raises(host.PortOpenError):
        host.Device("socket://127.0.0.1:1")
