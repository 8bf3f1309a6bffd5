"""The statistics snapshot of a device connection."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any


@dataclass(frozen=True)
class DeviceStats:
    """Counters of one :class:`~host.Device` since it was opened (across reconnects).

    Attributes:
        bytes_in: bytes received (serial links and the CAN command tunnel).
        frames: serial frames decoded (on CAN: tunnel replies; see ``link`` for CAN frames).
        crc_errors: candidate frames whose CRC failed.
        bytes_skipped: received bytes that belonged to no valid frame.
        decoder_faults: all decoder fault counters added up (CRC, oversize, version, type, length).
        poses: poses delivered to the user.
        poses_lost: poses lost, counted by sequence-number gaps.
        duplicates: poses dropped as duplicates or out-of-order arrivals (never delivered).
        late_parts: velocity/raw messages that came after their pose had been delivered.
        incomplete: poses delivered without a velocity/raw part the stream should carry.
        restarts: device restarts noticed in the stream.
        disconnects: times the port vanished.
        reconnects: times the port was opened again.
        unmatched_replies: replies that matched no outstanding request (late or foreign).
        callback_errors: exceptions raised by user callbacks (logged, never propagated).
        internal_errors: exceptions inside the reader's processing (logged; a bug: report it).
        rate_hz: rate of the poses received in the last second, by their device times, Hz.
        last_pose_age_s: time since the last pose arrived, s (``None`` before the first).
        last_rtt_s: round-trip time of the last ping, s (``None`` before the first).
        link: every counter of the link decoder (CAN join faults as ``can_*``).
    """

    bytes_in: int
    frames: int
    crc_errors: int
    bytes_skipped: int
    decoder_faults: int
    poses: int
    poses_lost: int
    duplicates: int
    late_parts: int
    incomplete: int
    restarts: int
    disconnects: int
    reconnects: int
    unmatched_replies: int
    callback_errors: int
    internal_errors: int
    rate_hz: float
    last_pose_age_s: float | None
    last_rtt_s: float | None
    link: dict[str, int] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


#: Decoder counters summed into ``decoder_faults``.
FAULT_KEYS = ("crc_errors", "oversize", "bad_version", "unknown_type", "bad_length")
