"""The bench's ports under a host that stops reading for a while, with the host's own client
on the other side: what it reads afterwards is still well formed."""

from __future__ import annotations

import time

import can
import pytest

from firmware_model.bench.ports import SlcanPort

pytestmark = pytest.mark.hil


def test_slcan_adapter_drops_whole_frames_when_its_host_stops_reading() -> None:
    """A real slcan adapter drops frames when its USB buffer is full, never part of a line:
    python-can's slcan client must read only whole, valid frames after a stall."""
    port = SlcanPort()
    bus = can.Bus(interface="slcan", channel=str(port._pty.path), bitrate=1_000_000,
                  sleep_after_open=0)  # fmt: skip
    try:
        # The client's C, S8, O: the adapter opens. A pty hands the master what the client
        # wrote a moment later (the kernel pushes it from a work queue), so poll for it.
        deadline = time.monotonic() + 2.0
        while not port.adapter.is_open and time.monotonic() < deadline:
            port.read_frames()
            time.sleep(0.001)
        assert port.adapter.is_open, port.adapter
        sent = [(0x100 + k % 3, bytes([k & 0xFF, 1, 2, 3, 4, 5, 6, (k >> 8) & 0xFF]))
                for k in range(6000)]  # fmt: skip
        for k in range(0, 3000, 3):  # 1000 poses of three frames, nobody reading
            port.write_frames(sent[k : k + 3])
        got = []
        for k in range(3000, len(sent), 3):  # the host reads again, the board goes on
            for _ in range(3):
                msg = bus.recv(timeout=0.5)
                assert msg is not None
                got.append((msg.arbitration_id, bytes(msg.data)))
            port.read_frames()
            port.write_frames(sent[k : k + 3])
        while (msg := bus.recv(timeout=0.5)) is not None:
            got.append((msg.arbitration_id, bytes(msg.data)))
            port.read_frames()
        assert 0 < len(got) < len(sent), "the stall should have filled the adapter"
        it = iter(sent)
        assert all(frame in it for frame in got), "frames out of order or not sent"
    finally:
        bus.shutdown()
        port.close()
