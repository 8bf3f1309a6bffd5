"""The pose subscription: a slow consumer loses the oldest poses, and is told how many."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

import host
from host._subscription import _END, PoseSubscription


def _pose(seq: int, lost: int = 0) -> host.Pose:
    return host.Pose(seq, seq * 1000, seq * 1e-3, 0.0, 0.0, 0.0, 2, lost_before=lost)


def test_overflow_drops_the_oldest_and_reports_them_as_lost() -> None:
    closed: list[object] = []
    sub: PoseSubscription[host.Pose] = PoseSubscription(closed.append, timeout=0.1, maxsize=3)
    for seq in range(1, 8):
        sub._put(_pose(seq, lost=1 if seq == 2 else 0))
    assert sub.overflowed == 4
    first = sub.get()
    # Poses 1..4 were dropped (and pose 2 carried one loss of its own): 4 + 1 before pose 5.
    assert (first.seq, first.lost_before) == (5, 5)
    assert [p.seq for p in (sub.get(), sub.get())] == [6, 7]
    with pytest.raises(host.DeviceTimeoutError):
        sub.get()
    sub._put(_END)
    with pytest.raises(StopIteration):
        sub.get()
    assert closed == [sub]
    sub.close()  # idempotent
    assert closed == [sub]


def test_events_only_when_asked() -> None:
    event = host.LinkEvent("disconnected", 1.0, "gone")
    plain: PoseSubscription[host.Pose] = PoseSubscription(lambda s: None, timeout=0.01)
    plain._put(event)
    with pytest.raises(host.DeviceTimeoutError):
        plain.get()
    both: PoseSubscription[host.Pose | host.LinkEvent] = PoseSubscription(
        lambda s: None, timeout=0.01, events=True
    )
    both._put(event)
    assert both.get() is event


@given(st.text(max_size=60))
def test_url_parser_refuses_garbage_with_url_errors_only(text: str) -> None:
    try:
        host.parse_url(text)
    except host.UrlError as err:
        assert "valid forms" in str(err) or "option" in str(err)
