"""A protocol-speaking fake board for the host tests (a test double, not the firmware).

It speaks only through :mod:`protocol` (``encode``, ``StreamDecoder``, the CAN mapping) over a
real OS-level link: a pty pair in raw mode, a TCP socket on 127.0.0.1, python-can's virtual bus,
or an slcan adapter emulated on a pty (python-can's own ``slcan`` interface is the client). It
streams a circle at a configurable rate and answers every request, and it misbehaves on demand:
NACKs, delays, silence, dropped, duplicated or swapped poses, and a port that vanishes and comes
back (a pty re-created behind the same symlink path, a TCP listener closed and reopened).

Run it by hand (for ``opws monitor`` and friends)::

    python tests/host/fakedevice.py pty|tcp|slcan [--rate HZ] [--content pose,velocity]
"""

from __future__ import annotations

import contextlib
import math
import os
import select
import socket
import tempfile
import threading
import time
import tty
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import can

from protocol import (
    CAN_BY_NAME,
    DEFAULT_BASE_ID,
    PARAMS,
    PARAMS_BY_ID,
    PROTOCOL_MINOR,
    DeviceState,
    ErrorCode,
    ResetKind,
    StatusFlag,
    StreamContent,
    StreamDecoder,
    encode,
    encode_can,
    message,
    pose_to_can,
    tunnel_chunks,
)
from protocol.can import needs_sync
from protocol.framing import Frame

# ------------------------------------------------------------------------------------------
# Links: the OS-level ports the fake board appears on
# ------------------------------------------------------------------------------------------


class Link:
    """One port of the fake board. Serial links move bytes, CAN links move (id, data)."""

    is_can = False
    url = ""

    def read(self, timeout: float) -> Any:
        raise NotImplementedError

    def write(self, data: Any) -> bool | None:
        """Send ``data``; False when it was dropped (the board flags TX_OVERFLOW)."""
        raise NotImplementedError

    def vanish(self) -> None:
        raise NotImplementedError(f"{type(self).__name__} cannot vanish")

    def restore(self) -> None:
        raise NotImplementedError(f"{type(self).__name__} cannot vanish")

    def close(self) -> None:
        raise NotImplementedError


class _PtyPort:
    """A pty pair in raw mode whose slave is reached through a stable symlink."""

    def __init__(self, path: str) -> None:
        self.path = path
        self.master: int | None = None
        self.slave: int | None = None
        self.open()

    def open(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)
        os.set_blocking(master, False)
        self.master, self.slave = master, slave
        tmp = self.path + ".new"
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        os.symlink(os.ttyname(slave), tmp)
        os.replace(tmp, self.path)

    def close(self) -> None:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(self.path)
        for fd in (self.master, self.slave):
            if fd is not None:
                os.close(fd)
        self.master = self.slave = None

    def read(self, timeout: float) -> bytes:
        if self.master is None:
            time.sleep(timeout)
            return b""
        ready, _, _ = select.select([self.master], [], [], timeout)
        if not ready:
            return b""
        try:
            return os.read(self.master, 4096)
        except OSError:
            return b""

    def write(self, data: bytes) -> bool:
        """Write ``data``; False when (part of) it was dropped because nobody read."""
        if self.master is None:
            return False
        view = memoryview(data)
        deadline = time.monotonic() + 0.002
        while view:
            try:
                n = os.write(self.master, view)
                view = view[n:]
            except BlockingIOError:
                if time.monotonic() > deadline:
                    return False  # nobody reads: the bytes are lost, as on a UART
                time.sleep(0.0005)
            except OSError:
                return False
        return True


class PtyLink(Link):
    """A serial port on a pty; ``url`` is a symlink path that survives vanish/restore."""

    def __init__(self, directory: str | None = None) -> None:
        self._dir = directory or tempfile.mkdtemp(prefix="opws-fake-")
        self._own_dir = directory is None
        self.port = _PtyPort(os.path.join(self._dir, "ttyFAKE0"))
        self.url = self.port.path

    def read(self, timeout: float) -> bytes:
        return self.port.read(timeout)

    def write(self, data: bytes) -> bool:
        return self.port.write(data)

    def vanish(self) -> None:
        self.port.close()

    def restore(self) -> None:
        self.port.open()

    def close(self) -> None:
        self.port.close()
        if self._own_dir:
            with contextlib.suppress(OSError):
                os.rmdir(self._dir)


class TcpLink(Link):
    """A TCP server on 127.0.0.1 for pyserial's ``socket://``; one client at a time."""

    def __init__(self) -> None:
        self._listener: socket.socket | None = None
        self._client: socket.socket | None = None
        self.port = 0
        self._listen()
        self.url = f"socket://127.0.0.1:{self.port}"

    def _listen(self) -> None:
        lst = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        lst.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        lst.bind(("127.0.0.1", self.port))
        lst.listen(1)
        self.port = lst.getsockname()[1]
        self._listener = lst

    def read(self, timeout: float) -> bytes:
        socks = [s for s in (self._listener, self._client) if s is not None]
        if not socks:
            time.sleep(timeout)
            return b""
        ready, _, _ = select.select(socks, [], [], timeout)
        data = b""
        for s in ready:
            if s is self._listener:
                conn, _ = s.accept()
                conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                if self._client is not None:
                    self._client.close()
                self._client = conn
            else:
                try:
                    data = s.recv(4096)
                except OSError:
                    data = b""
                if not data:
                    s.close()
                    self._client = None
        return data

    def write(self, data: bytes) -> None:
        if self._client is None:
            return
        try:
            self._client.sendall(data)
        except OSError:
            self._client.close()
            self._client = None

    def vanish(self) -> None:
        for s in (self._client, self._listener):
            if s is not None:
                s.close()
        self._client = self._listener = None

    def restore(self) -> None:
        self._listen()

    def close(self) -> None:
        self.vanish()


class VirtualCanLink(Link):
    """python-can's in-process virtual bus; ``url`` is ``can://virtual/CHANNEL``."""

    is_can = True
    _count = 0

    def __init__(self, base: int = DEFAULT_BASE_ID) -> None:
        VirtualCanLink._count += 1
        self.channel = f"opws-fake-{os.getpid()}-{VirtualCanLink._count}"
        self.bus = can.Bus(interface="virtual", channel=self.channel)
        self.url = f"can://virtual/{self.channel}" + (
            "" if base == DEFAULT_BASE_ID else f"?base=0x{base:X}"
        )

    def read(self, timeout: float) -> list[tuple[int, bytes]]:
        out = []
        msg = self.bus.recv(timeout)
        while msg is not None:
            out.append((msg.arbitration_id, bytes(msg.data)))
            msg = self.bus.recv(0)
        return out

    def write(self, data: tuple[int, bytes]) -> None:
        self.bus.send(can.Message(arbitration_id=data[0], data=data[1], is_extended_id=False))

    def close(self) -> None:
        self.bus.shutdown()


class SlcanPtyLink(Link):
    """An slcan (Lawicel ASCII) CAN adapter on a pty, for python-can's ``slcan`` interface.

    Commands from the host end in CR: ``S0``..``S8`` set the bitrate, ``O`` opens, ``C``
    closes, ``V`` asks the version, ``tIIIL<data hex>`` sends a standard frame; each is answered
    with CR (``z`` CR for a transmitted frame). Received frames go to the host as
    ``tIIIL<data hex>`` CR, only while the channel is open.
    """

    is_can = True

    def __init__(self) -> None:
        self._dir = tempfile.mkdtemp(prefix="opws-slcan-")
        self.port = _PtyPort(os.path.join(self._dir, "ttySLCAN0"))
        self.url = f"can://slcan{self.port.path}?bitrate=1000000&sleep_after_open=0"
        self._line = bytearray()
        self.is_open = False
        self.commands: list[str] = []

    def read(self, timeout: float) -> list[tuple[int, bytes]]:
        out: list[tuple[int, bytes]] = []
        for byte in self.port.read(timeout):
            if byte not in (0x0D, 0x07):
                self._line.append(byte)
                continue
            line = self._line.decode("ascii", "replace")
            self._line.clear()
            if not line:
                continue
            self.commands.append(line[0])
            if line[0] == "t":
                try:
                    ident, dlc = int(line[1:4], 16), int(line[4])
                    data = bytes.fromhex(line[5 : 5 + 2 * dlc])
                except ValueError:
                    self.port.write(b"\a")
                    continue
                out.append((ident, data))
                self.port.write(b"z\r")
            elif line[0] == "O":
                self.is_open = True
                self.port.write(b"\r")
            elif line[0] == "C":
                self.is_open = False
                self.port.write(b"\r")
            elif line[0] == "V":
                self.port.write(b"V1013\r")
            else:
                self.port.write(b"\r")
        return out

    def write(self, data: tuple[int, bytes]) -> None:
        if self.is_open:
            ident, payload = data
            self.port.write(f"t{ident:03X}{len(payload)}{payload.hex().upper()}\r".encode())

    def vanish(self) -> None:
        self.port.close()
        self.is_open = False

    def restore(self) -> None:
        self._line.clear()
        self.port.open()

    def close(self) -> None:
        self.port.close()
        with contextlib.suppress(OSError):
            os.rmdir(self._dir)


# ------------------------------------------------------------------------------------------
# The board
# ------------------------------------------------------------------------------------------

#: Steps the board may fall behind before it stops sending the stream for them.
_MAX_BEHIND = 50


@dataclass
class Faults:
    """Misbehaviour to inject, consumed as it happens."""

    nacks: dict[str, tuple[int, int]] = field(default_factory=dict)  # request -> (code, param)
    ignore_requests: int = 0  # the next N requests get no reply at all
    ignore: dict[str, int] = field(default_factory=dict)  # request -> next N get no reply
    lose: dict[str, int] = field(
        default_factory=dict
    )  # request -> next N carried out, replies lost
    silent_until: float = 0.0  # requests before this host time get no reply (booting)
    reply_delay_s: float = 0.0
    drop_poses: int = 0  # the next N poses are not sent (sequence still advances)
    duplicate_poses: int = 0  # the next N poses are sent twice
    swap_next: bool = False  # send the next two poses in reverse order
    protocol_major: int = 1


class FakeDevice:
    """A fake opws board on ``link``.

    Args:
        link: the port it appears on.
        rate_hz: pose rate (sets stream_divider = 1e6 / (rate_hz * step_us)).
        step_us: ΔT, µs.
        content: stream content bits.
        boot_s, bias_s: time in BOOT and BIAS_ESTIMATION before READY, s.
        t0_us: device time at start, µs (start near 2**32 to test wrapping).
        seq0: pose_seq at start.
    """

    DEVICE_ID = 0x0F5E0001
    FIRMWARE = (0, 9, 1)

    def __init__(
        self,
        link: Link,
        *,
        rate_hz: float = 500.0,
        step_us: int = 1000,
        content: int = StreamContent.POSE,
        boot_s: float = 0.0,
        bias_s: float = 0.0,
        t0_us: int = 0,
        seq0: int = 0,
        base: int = DEFAULT_BASE_ID,
    ) -> None:
        self.link = link
        self.base = base
        self.faults = Faults()
        self.config = {p.id: p.default for p in PARAMS}
        self.config[1] = step_us
        self.config[22] = max(1, round(1e6 / (rate_hz * step_us)))
        self.config[23] = int(content)
        self.saved = dict(self.config)
        self.requests: list[Frame] = []
        self.poses_sent = 0
        self.poses_dropped = 0
        #: pose_seq of every pose the fake scheduled but did not send because its own thread
        #: fell more than _MAX_BEHIND steps behind (a starved process on a loaded machine):
        #: the device's loss, flagged TX_OVERFLOW on its next pose, not the host's.
        self.unsent_seqs: set[int] = set()
        self._boot_s, self._bias_s = boot_s, bias_s
        self._t0_us, self._seq0 = t0_us, seq0
        self._decoder = StreamDecoder()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._vanished = False
        self._held: list[Any] = []
        self._actions: deque[tuple[str, threading.Event]] = deque()
        self._replies: deque[tuple[float, bytes]] = deque()
        self._boot(time.monotonic())
        self._thread = threading.Thread(target=self._run, name="fake-device", daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        return self.link.url

    # ---- control ----------------------------------------------------------------------------

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        self.link.close()

    def vanish(self) -> None:
        """Unplug: the port disappears (the board keeps running and counting poses)."""
        self._do("vanish")

    def restore(self) -> None:
        """Plug back in at the same URL."""
        self._do("restore")

    def _do(self, action: str) -> None:
        """Have the board's own thread act on its port (never under a read in progress)."""
        done = threading.Event()
        self._actions.append((action, done))
        if not done.wait(5.0):
            raise RuntimeError(f"fake device did not {action}")

    def next_seq(self) -> int:
        """pose_seq of the last pose scheduled (the next one gets this + 1)."""
        with self._lock:
            return self._seq

    def wait_requests(self, name: str, count: int = 1, timeout: float = 2.0) -> list[Frame]:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            found = [r for r in self.requests if r.type == name]
            if len(found) >= count:
                return found
            time.sleep(0.005)
        return [r for r in self.requests if r.type == name]

    # ---- model ------------------------------------------------------------------------------

    def _boot(self, now: float) -> None:
        self.boots = getattr(self, "boots", 0) + 1
        self._start = now
        self._seq = self._seq0
        self._steps = 0
        self._t_us = self._t0_us
        self._last_sync_t: int | None = None
        self._x = self._y = self._h = 0.0
        self._dist = 0.0
        self._flags = 0
        self._next_step = now

    def _state(self, now: float) -> DeviceState:
        up = now - self._start
        if up < self._boot_s:
            return DeviceState.BOOT
        if up < self._boot_s + self._bias_s:
            return DeviceState.BIAS_ESTIMATION
        return DeviceState.READY

    def _status(self, now: float) -> int:
        status = int(self._state(now)) | self._flags
        if self.config != self.saved:
            status |= StatusFlag.CONFIG_UNSAVED
        return status

    def _uptime_us(self, now: float) -> int:
        return self._t0_us + round((now - self._start) * 1e6)

    def _step(self, now: float, send: bool = True) -> None:
        """Advance one ΔT and stream the pose if the divider says so."""
        step_us = self.config[1]
        dt = step_us * 1e-6
        speed, omega = 0.5, 0.5  # a circle of radius 1 m
        self._x += speed * math.cos(self._h) * dt
        self._y += speed * math.sin(self._h) * dt
        self._h = math.remainder(self._h + omega * dt, 2 * math.pi)
        self._dist += speed * dt
        self._steps += 1
        self._t_us = self._t_us + step_us
        divider = self.config[22]
        if divider and self._steps % divider == 0:
            # pose_seq counts the poses scheduled (PROTOCOL.md §8): a gap is always a loss.
            self._seq = (self._seq + 1) & 0xFFFFFFFF
            if send:
                self._send_pose(now, speed, omega)
            else:
                self._flags |= StatusFlag.TX_OVERFLOW
                self.unsent_seqs.add(self._seq)

    def _send_pose(self, now: float, speed: float, omega: float) -> None:
        status = self._status(now)
        self._flags &= ~(StatusFlag.POSE_SET | StatusFlag.TX_OVERFLOW)
        if self.faults.drop_poses:
            self.faults.drop_poses -= 1
            self.poses_dropped += 1
            return
        content = self.config[23]
        seq, t_us = self._seq, self._t_us & 0xFFFFFFFF
        vx, vy = speed * math.cos(self._h), speed * math.sin(self._h)
        pose = {
            "pose_seq": seq,
            "t_us": t_us,
            "status": status,
            "x_m": self._x,
            "y_m": self._y,
            "heading_rad": self._h,
        }
        counts = (round(self._dist * 1e5), round(self._dist * 2e4))
        if self.link.is_can:
            raw = {f.name: f.to_raw(pose[f.name], "pose") for f in message("pose").fields}
            sync = needs_sync(seq, t_us, self._last_sync_t)
            if sync:
                self._last_sync_t = t_us
            out: list[Any] = list(pose_to_can(raw, self.base, sync=sync))
            if content & StreamContent.VELOCITY:
                v = {"seq": seq & 0xFF, "vx_mps": vx, "vy_mps": vy, "omega_radps": omega}
                out.append(encode_can("velocity", v, self.base))
            if content & StreamContent.RAW:
                enc = {"seq": seq & 0xFF, "count_x": counts[0], "count_y": counts[1]}
                out.append(encode_can("raw_enc", enc, self.base))
                gyro = {"seq": seq & 0xFF, "gyro_sum_rad": self._h}
                out.append(encode_can("raw_gyro", gyro, self.base))
                tally = {
                    "seq": seq & 0xFF,
                    "gyro_ok": seq & 0xFFFF,
                    "gyro_bad": 0,
                    "enc_illegal": 0,
                }
                out.append(encode_can("raw_counts", tally, self.base))
        else:
            data = encode("pose", pose, seq & 0xFF)
            if content & StreamContent.VELOCITY:
                v = {"pose_seq": seq, "vx_mps": vx, "vy_mps": vy, "omega_radps": omega}
                data += encode("velocity", v, seq & 0xFF)
            if content & StreamContent.RAW:
                r = {
                    "pose_seq": seq,
                    "count_x": counts[0],
                    "count_y": counts[1],
                    "gyro_sum_rad": self._h,
                    "gyro_ok": seq & 0xFFFF,
                    "gyro_bad": 0,
                    "enc_illegal": 0,
                }
                data += encode("raw", r, seq & 0xFF)
            out = [data]
        self.poses_sent += 1
        if self.faults.duplicate_poses:
            self.faults.duplicate_poses -= 1
            out = out + out
        if self.faults.swap_next:
            self.faults.swap_next = False
            self._held = out
            return
        self._write(out)
        if self._held:
            held, self._held = self._held, []
            self._write(held)

    def _write(self, items: list[Any]) -> None:
        if self._vanished:
            return
        for item in items:
            if self.link.write(item) is False:
                self._flags |= StatusFlag.TX_OVERFLOW  # reported with the next pose

    def _reply(self, name: str, fields: dict[str, Any], req: Frame, now: float) -> None:
        lose = self.faults.lose
        if lose.get(req.type):
            lose[req.type] -= 1
            return
        data = encode(name, fields, req.seq)
        self._replies.append((now + self.faults.reply_delay_s, data))

    def _flush_replies(self, now: float) -> None:
        while self._replies and self._replies[0][0] <= now:
            data = self._replies.popleft()[1]
            if self.link.is_can:
                tx = CAN_BY_NAME["tunnel_to_host"].can_id(self.base)
                self._write([(tx, chunk) for chunk in tunnel_chunks(data)])
            else:
                self._write([data])

    def _handle(self, req: Frame, now: float) -> None:
        self.requests.append(req)
        f = self.faults
        if now < f.silent_until:
            return
        if f.ignore_requests:
            f.ignore_requests -= 1
            return
        if f.ignore.get(req.type):
            f.ignore[req.type] -= 1
            return
        msg = message(req.type)
        ack = {"req_type": msg.type_id, "req_seq": req.seq}
        if req.type in f.nacks:
            code, pid = f.nacks.pop(req.type)
            self._reply("nack", {**ack, "error": code, "param_id": pid}, req, now)
            return
        fields = req.fields
        if req.type == "ping":
            pong = {"req_seq": req.seq, "token": fields["token"], "uptime_us": self._uptime_us(now)}
            self._reply("pong", pong, req, now)
        elif req.type == "get_info":
            info = {
                "req_seq": req.seq,
                "protocol_major": f.protocol_major,
                "protocol_minor": PROTOCOL_MINOR,
                "fw_major": self.FIRMWARE[0],
                "fw_minor": self.FIRMWARE[1],
                "fw_patch": self.FIRMWARE[2],
                "device_id": self.DEVICE_ID,
                "clock_hz": 168_000_000,
                "step_us": self.config[1],
                "status": self._status(now),
                "uptime_us": self._uptime_us(now),
            }
            self._reply("info", info, req, now)
        elif req.type == "set_pose":
            self._x, self._y, self._h = fields["x_m"], fields["y_m"], fields["heading_rad"]
            self._flags |= StatusFlag.POSE_SET
            self._reply("ack", ack, req, now)
        elif req.type == "reset":
            kind = int(fields["kind"])
            if kind not in set(ResetKind):
                self._reply("nack", {**ack, "error": ErrorCode.BAD_VALUE, "param_id": 0}, req, now)
                return
            self._reply("ack", ack, req, now)
            if kind == ResetKind.POSE:
                self._x = self._y = self._h = 0.0
                self._flags |= StatusFlag.POSE_SET
            elif kind == ResetKind.DEFAULTS:
                self.config = {p.id: p.default for p in PARAMS}
            elif kind == ResetKind.REBOOT:
                self._flush_replies(now + 1e9)
                self._boot(now)
        elif req.type in ("get_config", "set_config"):
            pid = int(fields["param_id"])
            p = PARAMS_BY_ID.get(pid)
            if p is None:
                nack = {**ack, "error": ErrorCode.UNKNOWN_PARAM, "param_id": pid}
                self._reply("nack", nack, req, now)
                return
            if req.type == "set_config":
                value = int(fields["value"])
                if not p.check_raw(value):
                    nack = {**ack, "error": ErrorCode.OUT_OF_RANGE, "param_id": pid}
                    self._reply("nack", nack, req, now)
                    return
                self.config[pid] = value
            value = {"req_seq": req.seq, "param_id": pid, "value": self.config[pid]}
            self._reply("config_value", value, req, now)
        elif req.type == "save_config":
            self.saved = dict(self.config)
            self._reply("ack", ack, req, now)
        elif req.type == "set_stream":
            divider, content = int(fields["divider"]), int(fields["content"])
            if divider > 1000 or not 1 <= content <= 7:
                nack = {**ack, "error": ErrorCode.OUT_OF_RANGE, "param_id": 0}
                self._reply("nack", nack, req, now)
                return
            self.config[22], self.config[23] = divider, content
            self._reply("ack", ack, req, now)

    def _run(self) -> None:
        tunnel_rx = CAN_BY_NAME["tunnel_to_device"].can_id(self.base)
        while not self._stop.is_set():
            while self._actions:
                action, done = self._actions.popleft()
                if action == "vanish":
                    self._vanished = True
                    self.link.vanish()
                else:
                    self.link.restore()
                    self._vanished = False
                done.set()
            with self._lock:
                link = self.link
                vanished = self._vanished
            data = link.read(0.0005) if not vanished else (time.sleep(0.0005) or b"")
            now = time.monotonic()
            with self._lock:
                if link.is_can:
                    frames: list[Frame] = []
                    for ident, payload in data or []:
                        if ident == tunnel_rx:
                            frames += self._decoder.feed(payload)
                else:
                    frames = self._decoder.feed(data) if data else []
                for req in frames:
                    if message(req.type).direction == "to_device":
                        self._handle(req, now)
                step_s = self.config[1] * 1e-6
                behind = int((now - self._next_step) / step_s)
                while self._next_step + step_s <= now:
                    self._next_step += step_s
                    # Far behind (a link that would not take the bytes): compute the steps but
                    # send nothing for them, as a firmware with a full TX buffer would.
                    self._step(now, send=behind <= _MAX_BEHIND)
                    behind -= 1
                self._flush_replies(now)


def make_link(kind: str) -> Link:
    """A link of ``kind``: ``pty``, ``tcp``, ``can-virtual`` or ``slcan``."""
    if kind == "pty":
        return PtyLink()
    if kind == "tcp":
        return TcpLink()
    if kind == "can-virtual":
        return VirtualCanLink()
    if kind == "slcan":
        return SlcanPtyLink()
    raise ValueError(f"unknown link kind {kind!r}")


def main() -> None:  # pragma: no cover - manual use
    import argparse
    import signal

    parser = argparse.ArgumentParser(description="run the fake opws board")
    parser.add_argument("kind", choices=["pty", "tcp", "slcan"])
    parser.add_argument("--rate", type=float, default=100.0)
    parser.add_argument("--content", default="pose")
    args = parser.parse_args()
    content = 0
    for name in args.content.split(","):
        content |= StreamContent[name.upper()]
    dev = FakeDevice(make_link(args.kind), rate_hz=args.rate, content=content)
    print(dev.url, flush=True)

    def on_term(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, on_term)
    try:
        while True:
            time.sleep(1)
    except KeyboardInterrupt:
        dev.stop()


if __name__ == "__main__":  # pragma: no cover
    main()
