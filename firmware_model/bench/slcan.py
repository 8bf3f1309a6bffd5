"""The board's side of an slcan (Lawicel ASCII) USB-CAN adapter.

``opws serve --link can --port slcan`` makes the simulated board appear behind an slcan adapter
on a pty, so python-can's own ``slcan`` interface (or any slcan tool) talks to it. This module is
the adapter's text protocol, with no I/O: commands from the host come in as bytes, frames from
the board go out as lines.

Commands understood (each ends with CR): ``O`` open, ``L`` open listen-only, ``C`` close,
``Sn`` bit rate (n = 0..8: 10 k .. 1 M), ``Yn`` data bit rate (accepted, CAN FD is not
modelled), ``sxxyy`` BTR registers, ``V`` / ``v`` version, ``N`` serial number, ``F`` status
flags, ``Zn`` time stamps off/on, ``tiiildd..`` transmit a standard frame. Extended and remote
frames (``T``, ``r``, ``R``) are refused: the board's bus carries classic 11-bit data frames
only. A command answers CR on success (``z`` CR after a transmission) and BEL (0x07) on error,
as the Lawicel CAN232/CANUSB manual defines.
"""

from __future__ import annotations

from dataclasses import dataclass, field

#: ``Sn`` code -> bit rate (Lawicel CANUSB manual, command ``Sn``).
BITRATES = {
    0: 10_000,
    1: 20_000,
    2: 50_000,
    3: 100_000,
    4: 125_000,
    5: 250_000,
    6: 500_000,
    7: 800_000,
    8: 1_000_000,
}

OK = b"\r"
ERROR = b"\a"
_MAX_LINE = 64  # longer than any command: an extended frame with 8 data bytes is 27 bytes


@dataclass
class SlcanCounters:
    """What the adapter saw; ``frames_dropped_full``: frames its host did not read in time."""

    commands: int = 0
    errors: int = 0
    frames_from_host: int = 0
    frames_to_host: int = 0
    frames_dropped_closed: int = 0
    frames_dropped_full: int = 0


@dataclass
class SlcanAdapter:
    """Parses host commands and formats board frames.

    Attributes:
        bitrate: the bit rate set by ``Sn`` (default 1 Mbit/s).
        is_open: whether the channel is open (frames flow only while open).
        timestamps: whether received frames carry the 16-bit millisecond time stamp (``Z1``).
        counters: what was exchanged.
    """

    bitrate: int = 1_000_000
    is_open: bool = False
    timestamps: bool = False
    listen_only: bool = False
    counters: SlcanCounters = field(default_factory=SlcanCounters)
    _line: bytearray = field(default_factory=bytearray, repr=False)

    def feed(self, data: bytes) -> tuple[bytes, list[tuple[int, bytes]]]:
        """Take bytes the host wrote.

        Returns:
            ``(reply, frames)``: the bytes to write back to the host, and the standard CAN
            frames ``(arbitration_id, data)`` it asked to transmit on the bus.
        """
        reply = bytearray()
        frames: list[tuple[int, bytes]] = []
        for byte in data:
            if byte in (0x0D, 0x0A):
                if self._line:
                    answer, frame = self._command(bytes(self._line))
                    reply += answer
                    if frame is not None:
                        frames.append(frame)
                    self._line.clear()
                elif byte == 0x0D:
                    reply += OK  # an empty command: many tools send CRs to flush the adapter
                continue
            if len(self._line) >= _MAX_LINE:
                self._line.clear()
                reply += self._error()[0]
                continue
            self._line.append(byte)
        return bytes(reply), frames

    def frame_line(self, can_id: int, data: bytes, t_ms: int = 0) -> bytes:
        """The line that reports a frame received from the bus, or b"" while closed."""
        if not self.is_open:
            self.counters.frames_dropped_closed += 1
            return b""
        self.counters.frames_to_host += 1
        line = f"t{can_id:03X}{len(data)}{data.hex().upper()}"
        if self.timestamps:
            line += f"{t_ms % 60_000:04X}"
        return line.encode() + OK

    def _command(self, line: bytes) -> tuple[bytes, tuple[int, bytes] | None]:
        self.counters.commands += 1
        try:
            text = line.decode("ascii")
        except UnicodeDecodeError:
            return self._error()
        head, rest = text[0], text[1:]
        if head in "OL" and not rest:
            self.is_open, self.listen_only = True, head == "L"
            return OK, None
        if head == "C" and not rest:
            self.is_open = False
            return OK, None
        if head == "S" and len(rest) == 1 and rest.isdigit() and int(rest) in BITRATES:
            if self.is_open:
                return self._error()  # the bit rate changes only while closed
            self.bitrate = BITRATES[int(rest)]
            return OK, None
        if head in "Ys" and rest:
            return self._error() if self.is_open else (OK, None)
        if head in "Vv" and not rest:
            return b"V1013\r" if head == "V" else b"vSTM32\r", None
        if head == "N" and not rest:
            return b"NOPWS\r", None
        if head == "F" and not rest:
            return b"F00\r", None
        if head == "Z" and rest in ("0", "1"):
            self.timestamps = rest == "1"
            return OK, None
        if head == "t":
            return self._transmit(rest)
        return self._error()

    def _transmit(self, rest: str) -> tuple[bytes, tuple[int, bytes] | None]:
        if not self.is_open or self.listen_only or len(rest) < 4:
            return self._error()
        try:
            can_id = int(rest[:3], 16)
            dlc = int(rest[3])
            data = bytes.fromhex(rest[4:])
        except ValueError:
            return self._error()
        if can_id > 0x7FF or dlc > 8 or len(data) != dlc:
            return self._error()
        self.counters.frames_from_host += 1
        return b"z\r", (can_id, data)

    def _error(self) -> tuple[bytes, None]:
        self.counters.errors += 1
        return ERROR, None
