"""What a transport hands up: stream parts (pose, velocity, raw) and reply frames.

Serial and CAN links carry the same stream with different field widths (the CAN pose has an
8-bit sequence byte and 24 bits of device time); a part records the width of its counters so the
stream assembler unwraps both the same way. Replies are :class:`protocol.Frame` values on either
link (on CAN they travel as serial bytes through the tunnel identifiers).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from protocol import Frame, PoseJoiner, StreamDecoder

#: Names of stream messages on the serial link.
STREAM_TYPES = frozenset({"pose", "velocity", "raw"})


@dataclass(frozen=True, slots=True)
class PosePart:
    """A pose as it came off the wire (counters still wrapped).

    Attributes:
        seq: pose sequence counter, modulo 2**seq_bits.
        seq_bits: width of ``seq`` (32 serial, 8 CAN).
        t_us: device time at the end of the step, µs, modulo 2**t_bits.
        t_bits: width of ``t_us`` (32 serial, 24 CAN).
        status: status word.
        x_m, y_m: position of the reported point, field frame, m.
        heading_rad: heading, rad, -pi..pi.
    """

    seq: int
    seq_bits: int
    t_us: int
    t_bits: int
    status: int
    x_m: float
    y_m: float
    heading_rad: float


@dataclass(frozen=True, slots=True)
class VelocityPart:
    """A velocity message (field frame) for the pose with the same sequence counter."""

    seq: int
    seq_bits: int
    vx_mps: float
    vy_mps: float
    omega_radps: float


@dataclass(frozen=True, slots=True)
class RawPart:
    """Raw sensor totals for the pose with the same sequence counter.

    On CAN the encoder counters arrive as 24-bit values (``count_bits`` 24) and the gyro sum in
    its own frame; fields a link does not carry are ``None``.
    """

    seq: int
    seq_bits: int
    count_x: int | None = None
    count_y: int | None = None
    count_bits: int = 32
    gyro_sum_rad: float | None = None
    gyro_ok: int | None = None
    gyro_bad: int | None = None
    enc_illegal: int | None = None


Part = PosePart | VelocityPart | RawPart
Item = Part | Frame


def part_from_frame(frame: Frame) -> Item:
    """Turn a serial stream frame into a part; other frames pass through unchanged."""
    f = frame.fields
    if frame.type == "pose":
        return PosePart(
            int(f["pose_seq"]),
            32,
            int(f["t_us"]),
            32,
            int(f["status"]),
            float(f["x_m"]),
            float(f["y_m"]),
            float(f["heading_rad"]),
        )
    if frame.type == "velocity":
        return VelocityPart(
            int(f["pose_seq"]),
            32,
            float(f["vx_mps"]),
            float(f["vy_mps"]),
            float(f["omega_radps"]),
        )
    if frame.type == "raw":
        return RawPart(
            int(f["pose_seq"]),
            32,
            int(f["count_x"]),
            int(f["count_y"]),
            32,
            float(f["gyro_sum_rad"]),
            int(f["gyro_ok"]),
            int(f["gyro_bad"]),
            int(f["enc_illegal"]),
        )
    return frame


class SerialLinkDecoder:
    """Bytes in, items out: a :class:`protocol.StreamDecoder` plus stream-part conversion."""

    def __init__(self) -> None:
        self.decoder = StreamDecoder()

    def feed(self, data: bytes | bytearray | memoryview) -> list[Item]:
        return [part_from_frame(fr) for fr in self.decoder.feed(data)]

    def stats(self) -> dict[str, int]:
        return self.decoder.stats.as_dict()


class CanLinkDecoder:
    """CAN frames in, items out: poses joined by sequence byte, replies from the tunnel."""

    def __init__(self, base: int) -> None:
        self.base = base
        self.joiner = PoseJoiner(base)
        self.tunnel = StreamDecoder()
        self._tunnel_id = base + 0x8
        self.ignored = 0

    def feed(
        self, arbitration_id: int, data: bytes | bytearray, *, extended: bool = False
    ) -> list[Item]:
        if extended:
            self.joiner.stats.foreign += 1
            return []
        if arbitration_id == self._tunnel_id:
            self.joiner.stats.frames += 1
            return list(self.tunnel.feed(data))
        pose, frame = self.joiner.feed(arbitration_id, data)
        if pose is not None:
            return [
                PosePart(
                    pose.seq, 8, pose.t_us, 24, pose.status, pose.x_m, pose.y_m, pose.heading_rad
                )
            ]
        if frame is None:
            return []
        f: dict[str, Any] = frame.fields
        if frame.type == "velocity":
            return [VelocityPart(f["seq"], 8, f["vx_mps"], f["vy_mps"], f["omega_radps"])]
        if frame.type == "raw_enc":
            return [RawPart(f["seq"], 8, count_x=f["count_x"], count_y=f["count_y"], count_bits=24)]
        if frame.type == "raw_gyro":
            return [RawPart(f["seq"], 8, gyro_sum_rad=f["gyro_sum_rad"])]
        if frame.type not in ("pose_a", "pose_b", "pose_c"):
            self.ignored += 1  # e.g. our own tunnel_to_device frames echoed by the bus
        return []

    def stats(self) -> dict[str, int]:
        out = {f"can_{k}": v for k, v in self.joiner.stats.as_dict().items()}
        out.update(self.tunnel.stats.as_dict())
        return out
