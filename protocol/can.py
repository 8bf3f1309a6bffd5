"""CAN mapping: classic CAN 2.0A frames (11-bit identifiers, up to 8 data bytes).

The device uses 16 identifiers from a configurable base (parameter ``can_base_id``, default
0x100); the offsets no frame uses are reserved. Stream frames carry a copy of the low byte of
``pose_seq`` in byte 0, so a host joins the frames of one pose (and the velocity and raw frames
that belong to it) by that byte. A pose is complete when ``pose_c`` arrives and ``pose_a`` and
``pose_b`` with the same sequence byte arrived since the previous ``pose_c``; the device sends
the frames of a group in the order it queues them.

``pose_seq`` and ``t_us`` travel in full only in ``pose_sync``, which leads the group of every
pose whose ``pose_seq`` is a multiple of :data:`SYNC_EVERY_POSES` and of any pose at least
:data:`SYNC_EVERY_US` after the last pose that had one (:func:`needs_sync`): a host that joins
mid-stream knows both in full after at most 16 poses or one second, without a request, and
unwraps the 8-bit sequence byte and the 24-bit time of the poses in between against them.

Commands and their replies travel as the serial byte stream of :mod:`protocol.framing`, cut into
pieces of 1 to 8 bytes on two tunnel identifiers; the receiver concatenates the data bytes of one
identifier and feeds them to a :class:`~protocol.framing.StreamDecoder`, whose CRC protects them.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import asdict, dataclass, field
from typing import Any, Final, NamedTuple

from protocol.catalogue import PARAMS_BY_NAME
from protocol.errors import FrameError
from protocol.fields import BINARY_ANGLE_32_RAD, Field, Number, raw_values

_BASE_PARAM: Final = PARAMS_BY_NAME["can_base_id"]
#: The base identifier of a device left at its default configuration (``can_base_id``).
DEFAULT_BASE_ID: Final = _BASE_PARAM.default
#: The highest base: the 16 identifiers from it must all be 11-bit (0x7F0 + 15 = 0x7FF).
MAX_BASE_ID: Final = _BASE_PARAM.hi
#: Identifiers the device reserves from its base (base .. base + 15).
ID_SPAN: Final = 16
MAX_STANDARD_ID: Final = 0x7FF
#: ``pose_sync`` leads the group of every pose whose pose_seq is a multiple of this ...
SYNC_EVERY_POSES: Final = 16
#: ... and of any pose this long (device time, µs) or more after the last one that had it.
SYNC_EVERY_US: Final = 1_000_000


@dataclass(frozen=True)
class CanMessage:
    """One CAN frame type.

    Attributes:
        name: lowercase name.
        offset: identifier = base + offset.
        fields: data fields in order, little-endian; a stream frame starts with ``seq``.
        content: the stream content it belongs to (``pose``, ``velocity``, ``raw``) or ``tunnel``.
        doc: what it carries.
        every: the frame comes with one group in ``every`` (at most; 1: with every group).
    """

    name: str
    offset: int
    fields: tuple[Field, ...]
    content: str
    doc: str
    every: int = 1

    @property
    def dlc(self) -> int:
        """Data length code: bytes of data (tunnel frames: up to 8)."""
        return sum(f.size for f in self.fields) if self.fields else 8

    @property
    def field_names(self) -> tuple[str, ...]:
        return tuple(f.name for f in self.fields)

    def can_id(self, base: int = DEFAULT_BASE_ID) -> int:
        return base + self.offset


_SEQ: Final = Field("seq", "u8", wrap=True, doc="low byte of pose_seq")

CAN_MESSAGES: Final[tuple[CanMessage, ...]] = (
    CanMessage(
        "pose_a",
        0x0,
        (
            _SEQ,
            Field("x_m", "i32", "m", 1e-6, doc="X of the reported point, field frame"),
            Field("status", "u16", doc="status word"),
        ),
        "pose",
        "First frame of a pose.",
    ),
    CanMessage(
        "pose_b",
        0x1,
        (
            _SEQ,
            Field("y_m", "i32", "m", 1e-6, doc="Y of the reported point, field frame"),
            Field(
                "t_us", "u24", "us", wrap=True, doc="low 24 bits of the device time, wraps 16.8 s"
            ),
        ),
        "pose",
        "Second frame of a pose.",
    ),
    CanMessage(
        "pose_c",
        0x2,
        (
            _SEQ,
            Field("heading_rad", "i32", "rad", BINARY_ANGLE_32_RAD, wrap=True, doc="binary angle"),
        ),
        "pose",
        "Last frame of a pose: completes it.",
    ),
    CanMessage(
        "velocity",
        0x3,
        (
            _SEQ,
            Field("vx_mps", "i16", "m/s", 1e-3, doc="velocity X, field frame"),
            Field("vy_mps", "i16", "m/s", 1e-3, doc="velocity Y, field frame"),
            Field("omega_radps", "i16", "rad/s", 1e-3, doc="angular rate"),
        ),
        "velocity",
        "Velocity of the reported point (coarser than serial: 1 mm/s, 1 mrad/s).",
    ),
    CanMessage(
        "raw_enc",
        0x4,
        (
            _SEQ,
            Field("count_x", "i24", "count", wrap=True, doc="low 24 bits of the X counter"),
            Field("count_y", "i24", "count", wrap=True, doc="low 24 bits of the Y counter"),
        ),
        "raw",
        "Raw encoder counters (wrap at 2^24; the host unwraps).",
    ),
    CanMessage(
        "raw_gyro",
        0x5,
        (
            _SEQ,
            Field("gyro_sum_rad", "i32", "rad", BINARY_ANGLE_32_RAD, wrap=True, doc="raw gyro sum"),
        ),
        "raw",
        "Raw integrated gyro angle before bias and scale.",
    ),
    CanMessage(
        "pose_sync",
        0x6,
        (
            Field("pose_seq", "u32", wrap=True, doc="the pose's full pose_seq"),
            Field("t_us", "u32", "us", wrap=True, doc="the pose's full t_us (32 bits, as serial)"),
        ),
        "pose",
        "Leads the group of the first pose after boot, of every pose whose pose_seq is a "
        "multiple of 16 and of any pose 1 s or more after the last one that had it: the full "
        "counters, for a host that joins mid-stream.",
        every=SYNC_EVERY_POSES,
    ),
    CanMessage(
        "raw_counts",
        0x7,
        (
            _SEQ,
            Field("gyro_ok", "u16", wrap=True, doc="gyro frames accepted since boot, mod 2^16"),
            Field("gyro_bad", "u16", wrap=True, doc="gyro frames refused since boot, mod 2^16"),
            Field(
                "enc_illegal",
                "u16",
                wrap=True,
                doc="illegal encoder transitions since boot, both axes, mod 2^16",
            ),
        ),
        "raw",
        "The raw counters of the serial raw message that the other raw frames do not carry.",
    ),
    CanMessage(
        "tunnel_to_host",
        0x8,
        (),
        "tunnel",
        "Replies: the bytes of one serial frame, in pieces of 8 (the last 1..8).",
    ),
    CanMessage(
        "tunnel_to_device",
        0x9,
        (),
        "tunnel",
        "Requests: serial frame bytes, 1..8 a CAN frame, concatenated by the device.",
    ),
)

#: Offsets of the 16 that no frame of this version uses: reserved, never sent.
RESERVED_OFFSETS: Final[tuple[int, ...]] = tuple(
    o for o in range(16) if o not in {m.offset for m in CAN_MESSAGES}
)

CAN_BY_NAME: Final[Mapping[str, CanMessage]] = {m.name: m for m in CAN_MESSAGES}
CAN_BY_OFFSET: Final[Mapping[int, CanMessage]] = {m.offset: m for m in CAN_MESSAGES}

#: The frames of one pose, in transmission order; the last completes the pose (``pose_sync``
#: leads them when :func:`needs_sync` says so).
POSE_FRAMES: Final = ("pose_a", "pose_b", "pose_c")


def needs_sync(pose_seq: int, t_us: int, last_sync_t_us: int | None) -> bool:
    """Whether the group of the pose (``pose_seq``, ``t_us``, both full 32-bit values) leads
    with ``pose_sync``: its pose_seq is a multiple of :data:`SYNC_EVERY_POSES`, or no pose has
    had one since boot (``last_sync_t_us`` None), or it comes :data:`SYNC_EVERY_US` or more
    after the last that had one (32-bit device time, wrapping)."""
    if pose_seq % SYNC_EVERY_POSES == 0 or last_sync_t_us is None:
        return True
    return (t_us - last_sync_t_us) & 0xFFFFFFFF >= SYNC_EVERY_US


def check_base(base: int) -> int:
    """Validate a base identifier: the 16 identifiers from it must be 11-bit. Any base works;
    one that is a multiple of 16 lets a receiver accept the 16 with one mask filter."""
    if isinstance(base, bool) or not isinstance(base, int) or not 0 <= base <= MAX_BASE_ID:
        raise ValueError(f"can_base_id: expected 0..0x{MAX_BASE_ID:03X}, got {base!r}")
    return base


def _pack(msg: CanMessage, raw: list[int]) -> bytes:
    out = bytearray()
    for f, r in zip(msg.fields, raw, strict=True):
        out += (r & ((1 << f.bits) - 1)).to_bytes(f.size, "little")
    return bytes(out)


def _unpack(msg: CanMessage, data: bytes | bytearray) -> list[int]:
    raw: list[int] = []
    pos = 0
    for f in msg.fields:
        raw.append(int.from_bytes(data[pos : pos + f.size], "little", signed=f.signed))
        pos += f.size
    return raw


def encode_can(
    name: str,
    fields: Mapping[str, Number],
    base: int = DEFAULT_BASE_ID,
    *,
    scaled: bool = True,
) -> tuple[int, bytes]:
    """Encode one stream frame to ``(arbitration_id, data)``.

    Args:
        name: CAN message name (not a tunnel).
        fields: every field, SI values when ``scaled`` else raw integers.
        base: the device's base identifier.
        scaled: whether ``fields`` holds SI values.

    Raises:
        ValueError: unknown name, missing/unknown fields, base out of range.
        FieldRangeError: a value outside its field's range.
    """
    msg = CAN_BY_NAME.get(name)
    if msg is None or msg.content == "tunnel":
        valid = [m.name for m in CAN_MESSAGES if m.content != "tunnel"]
        raise ValueError(f"unknown CAN stream frame {name!r}; valid: {', '.join(valid)}")
    check_base(base)
    missing = [n for n in msg.field_names if n not in fields]
    extra = [k for k in fields if k not in msg.field_names]
    if missing or extra:
        raise ValueError(f"{name}: fields {list(msg.field_names)} expected; got {sorted(fields)}")
    return msg.can_id(base), _pack(msg, raw_values(msg.fields, fields, scaled, name))


class CanFrameDecoded(NamedTuple):
    """A decoded CAN frame of ours.

    Attributes:
        type: CAN message name.
        arbitration_id: the identifier.
        fields: field values (SI for scaled fields); tunnel frames: ``{"data": bytes}``.
    """

    type: str
    arbitration_id: int
    fields: dict[str, Any]

    def to_dict(self) -> dict[str, Any]:
        """JSON form (tunnel data as a hex string)."""
        fields = {
            k: (v.hex() if isinstance(v, bytes | bytearray) else v) for k, v in self.fields.items()
        }
        return {"type": self.type, "arbitration_id": self.arbitration_id, "fields": fields}


def decode_can(
    arbitration_id: int, data: bytes | bytearray, base: int = DEFAULT_BASE_ID
) -> CanFrameDecoded | None:
    """Decode one CAN frame; ``None`` when the identifier is not one of ours.

    Raises:
        FrameError: the identifier is ours but the data length does not match its layout.
    """
    offset = arbitration_id - base
    msg = CAN_BY_OFFSET.get(offset) if 0 <= offset < ID_SPAN else None
    if msg is None:
        return None
    data = bytes(data)
    if msg.content == "tunnel":
        if not 1 <= len(data) <= 8:
            raise FrameError(f"{msg.name}: expected 1..8 data bytes, got {len(data)}")
        return CanFrameDecoded(msg.name, arbitration_id, {"data": data})
    if len(data) != msg.dlc:
        raise FrameError(f"{msg.name}: expected {msg.dlc} data bytes, got {len(data)}")
    raw = _unpack(msg, data)
    values = {f.name: f.from_raw(r) for f, r in zip(msg.fields, raw, strict=True)}
    return CanFrameDecoded(msg.name, arbitration_id, values)


def pose_to_can(
    pose_raw: Mapping[str, int], base: int = DEFAULT_BASE_ID, *, sync: bool = False
) -> list[tuple[int, bytes]]:
    """The CAN frames of a serial ``pose`` message given as raw integers.

    ``pose_raw`` holds the raw fields of :data:`protocol.catalogue` ``pose`` (pose_seq, t_us,
    status, x_m, y_m, heading_rad); the three pose frames carry pose_seq and t_us cut to their
    low 8 and 24 bits. With ``sync``, ``pose_sync`` (the full values) leads them.
    """
    seq = pose_raw["pose_seq"] & 0xFF
    lead = []
    if sync:
        lead.append(
            encode_can(
                "pose_sync",
                {"pose_seq": pose_raw["pose_seq"], "t_us": pose_raw["t_us"]},
                base,
                scaled=False,
            )
        )
    return [
        *lead,
        encode_can(
            "pose_a",
            {"seq": seq, "x_m": pose_raw["x_m"], "status": pose_raw["status"]},
            base,
            scaled=False,
        ),
        encode_can(
            "pose_b",
            {"seq": seq, "y_m": pose_raw["y_m"], "t_us": pose_raw["t_us"] & 0xFFFFFF},
            base,
            scaled=False,
        ),
        encode_can(
            "pose_c", {"seq": seq, "heading_rad": pose_raw["heading_rad"]}, base, scaled=False
        ),
    ]


def tunnel_chunks(stream: bytes) -> Iterator[bytes]:
    """Cut a serial byte stream into CAN data fields of at most 8 bytes."""
    for i in range(0, len(stream), 8):
        yield stream[i : i + 8]


@dataclass
class JoinerStats:
    """Counters of a :class:`PoseJoiner`.

    Attributes:
        frames: CAN frames of ours fed.
        poses: complete poses returned.
        incomplete: ``pose_c`` frames that arrived without both matching A and B (pose lost).
        stale: A, B or sync frames replaced before their C arrived (a frame of the pose was
            lost), and sync frames whose sequence byte did not match the pose they led.
        bad_length: frames of ours whose data length did not match (never decoded).
        foreign: frames whose identifier is not one of ours (other devices on the bus).
        synced: poses completed with their ``pose_sync`` (full pose_seq and t_us known).
    """

    frames: int = 0
    poses: int = 0
    incomplete: int = 0
    stale: int = 0
    bad_length: int = 0
    foreign: int = 0
    synced: int = 0

    def as_dict(self) -> dict[str, int]:
        return asdict(self)


class JoinedPose(NamedTuple):
    """A pose joined from its three CAN frames.

    ``seq`` is the 8-bit sequence byte and ``t_us`` the low 24 bits of device time; when the
    group led with ``pose_sync``, ``pose_seq`` and ``t_us_full`` are the full 32-bit values
    (else ``None``: the host unwraps the narrow ones against the last full pair). Values are SI
    as in the serial ``pose`` message.
    """

    seq: int
    t_us: int
    status: int
    x_m: float
    y_m: float
    heading_rad: float
    pose_seq: int | None = None
    t_us_full: int | None = None


@dataclass
class PoseJoiner:
    """Joins ``pose_a``/``pose_b``/``pose_c`` into poses; other frames are returned decoded.

    Attributes:
        base: the device's base identifier.
        stats: counters (lost and malformed frames are counted, never guessed).
    """

    base: int = DEFAULT_BASE_ID
    stats: JoinerStats = field(default_factory=JoinerStats)
    _a: CanFrameDecoded | None = None
    _b: CanFrameDecoded | None = None
    _sync: CanFrameDecoded | None = None

    def __post_init__(self) -> None:
        check_base(self.base)

    def feed(
        self, arbitration_id: int, data: bytes | bytearray
    ) -> tuple[JoinedPose | None, CanFrameDecoded | None]:
        """Take one CAN frame.

        Returns:
            ``(pose, frame)``: ``pose`` when this frame completed one; ``frame`` is the decoded
            frame when it is one of ours and well-formed, else ``None``.
        """
        try:
            frame = decode_can(arbitration_id, data, self.base)
        except FrameError:
            self.stats.bad_length += 1
            return None, None
        if frame is None:
            self.stats.foreign += 1
            return None, None
        self.stats.frames += 1
        if frame.type == "pose_sync":
            if self._sync is not None or self._a is not None or self._b is not None:
                self.stats.stale += 1  # the previous group lost its C (or the sync its pose)
            self._sync = frame
            self._a = self._b = None
        elif frame.type == "pose_a":
            if self._a is not None:
                self.stats.stale += 1
            self._a = frame
        elif frame.type == "pose_b":
            if self._b is not None:
                self.stats.stale += 1
            self._b = frame
        elif frame.type == "pose_c":
            a, b, sync = self._a, self._b, self._sync
            self._a = self._b = self._sync = None
            seq = frame.fields["seq"]
            if a is None or b is None or a.fields["seq"] != seq or b.fields["seq"] != seq:
                self.stats.incomplete += 1
                return None, frame
            full_seq = full_t = None
            if sync is not None:
                if sync.fields["pose_seq"] & 0xFF == seq:
                    full_seq, full_t = sync.fields["pose_seq"], sync.fields["t_us"]
                    self.stats.synced += 1
                else:
                    self.stats.stale += 1
            self.stats.poses += 1
            pose = JoinedPose(
                seq,
                b.fields["t_us"],
                a.fields["status"],
                a.fields["x_m"],
                b.fields["y_m"],
                frame.fields["heading_rad"],
                full_seq,
                full_t,
            )
            return pose, frame
        return None, frame
