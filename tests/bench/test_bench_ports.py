"""The board's host ports, driven by the clients a real host uses: pyserial and python-can."""

from __future__ import annotations

import os
import threading
import time

import can
import pytest
import serial

from firmware_model.bench.ports import PtyPort, SlcanPort, TcpPort, VirtualCanPort
from firmware_model.bench.slcan import SlcanAdapter


def until(predicate, timeout_s: float = 2.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.002)
    return False


def test_pty_carries_bytes_both_ways_in_raw_mode():
    port = PtyPort()
    try:
        with serial.serial_for_url(port.url, baudrate=921600, timeout=0.5) as host:
            payload = bytes(range(256))  # every byte value: raw mode, no translation
            port.write(payload)
            assert host.read(256) == payload
            host.write(b"\x11\x13\r\n\x03")
            got = bytearray()
            assert until(lambda: got.extend(port.read()) or len(got) == 5)
            assert bytes(got) == b"\x11\x13\r\n\x03"
    finally:
        port.close()
    assert not port.path.exists()


def test_pty_unplug_is_seen_by_the_host_and_replug_keeps_the_path():
    port = PtyPort()
    try:
        host = serial.serial_for_url(port.url, timeout=0.2)
        port.unplug()
        assert not os.path.exists(port.url)
        with pytest.raises(serial.SerialException):
            for _ in range(5):
                host.read(1)
        host.close()
        port.replug()
        with serial.serial_for_url(port.url, timeout=0.5) as again:
            port.write(b"back")
            assert again.read(4) == b"back"
        assert port.counters.connects == 2
    finally:
        port.close()


def test_pty_without_reader_drops_and_counts_instead_of_blocking():
    port = PtyPort()
    try:
        chunk = b"x" * 65536
        for _ in range(40):  # far more than a pty buffers
            port.write(chunk)
        assert port.counters.dropped > 0
        assert port.counters.bytes_out + port.counters.dropped == 40 * len(chunk)
    finally:
        port.close()


def test_tcp_port_with_pyserial_socket_url():
    port = TcpPort()
    try:
        with serial.serial_for_url(port.url, timeout=0.5) as host:
            assert port.wait_for_client(1.0)
            port.write(b"hello", block=True)
            assert host.read(5) == b"hello"
            host.write(b"cmd")
            got = bytearray()
            assert until(lambda: got.extend(port.read()) or len(got) == 3)
        port.unplug()
        with pytest.raises(serial.SerialException):
            serial.serial_for_url(port.url, timeout=0.2)
        port.replug()
        with serial.serial_for_url(port.url, timeout=0.5) as again:
            assert port.wait_for_client(1.0)
            port.write(b"!", block=True)
            assert again.read(1) == b"!"
    finally:
        port.close()


def test_tcp_without_client_drops_output():
    port = TcpPort()
    try:
        port.write(b"lost")
        assert port.counters.dropped == 4 and port.counters.bytes_out == 0
    finally:
        port.close()


@pytest.fixture
def slcan_port():
    port = SlcanPort(base=0x100)
    stop = threading.Event()
    received: list[tuple[int, bytes]] = []

    def service() -> None:
        while not stop.is_set():
            received.extend(port.read_frames())
            time.sleep(0.001)

    thread = threading.Thread(target=service, daemon=True)
    thread.start()
    yield port, received
    stop.set()
    thread.join()
    port.close()


def test_python_can_slcan_client_talks_to_the_adapter(slcan_port):
    port, received = slcan_port
    bus = can.Bus(
        interface="slcan", channel=str(port._pty.path), bitrate=1_000_000, sleep_after_open=0
    )
    try:
        assert until(lambda: port.adapter.is_open)
        assert port.adapter.bitrate == 1_000_000
        bus.send(can.Message(arbitration_id=0x109, data=b"\xa5\x5a\x01", is_extended_id=False))
        assert until(lambda: received == [(0x109, b"\xa5\x5a\x01")])
        port.write_frames([(0x100, bytes([1, 2, 3, 4, 5, 6, 7])), (0x102, b"")])
        first = bus.recv(timeout=1.0)
        second = bus.recv(timeout=1.0)
        assert (first.arbitration_id, bytes(first.data)) == (0x100, bytes([1, 2, 3, 4, 5, 6, 7]))
        assert (second.arbitration_id, bytes(second.data)) == (0x102, b"")
        assert not first.is_extended_id
    finally:
        bus.shutdown()
    assert until(lambda: not port.adapter.is_open)


def test_adapter_refuses_bad_commands_with_bel():
    adapter = SlcanAdapter()
    reply, frames = adapter.feed(b"t1008\r")  # closed: no transmit
    assert reply == b"\a" and frames == []
    reply, _ = adapter.feed(b"S9\rO\rS8\r")  # unknown rate; open; rate change while open
    assert reply == b"\a\r\a"
    reply, frames = adapter.feed(b"t7FF2AB\rt80010\rT0000010010\rt1002AABB\r")
    assert reply == b"\a\a\az\r" and frames == [(0x100, b"\xaa\xbb")]
    assert adapter.frame_line(0x123, b"\x01") == b"t1231" + b"01\r"
    adapter.feed(b"C\r")
    assert adapter.frame_line(0x123, b"\x01") == b"" and adapter.counters.frames_dropped_closed == 1


def test_virtual_can_port_in_process():
    port = VirtualCanPort("bench-test")
    host = can.Bus(interface="virtual", channel="bench-test")
    try:
        port.write_frames([(0x101, b"\x01\x02")])
        msg = host.recv(timeout=1.0)
        assert (msg.arbitration_id, bytes(msg.data)) == (0x101, b"\x01\x02")
        host.send(can.Message(arbitration_id=0x109, data=b"\x07", is_extended_id=False))
        got: list = []
        assert until(lambda: got.extend(port.read_frames()) or got == [(0x109, b"\x07")])
    finally:
        host.shutdown()
        port.close()
