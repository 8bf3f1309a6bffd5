"""Flash pages for configuration storage, with program/erase timing and power cuts.

Registers modelled (RM0090 section 3): ``FLASH_KEYR`` unlock sequence (0x45670123 then
0xCDEF89AB; a wrong key locks the interface until reset), ``CR.LOCK``, ``CR.EOPIE``, a page
(sector) erase (``SER`` + ``SNB`` + ``STRT``), a 32-bit word program (``PG``, ``PSIZE`` = x32)
and ``SR``: ``EOP`` (0; set at the end of an operation only when ``EOPIE`` is set, as on
silicon), ``WRPERR`` (4), ``PGAERR`` (5), ``PGSERR`` (7), ``BSY`` (16). Errors are flags, never
exceptions: a locked write sets ``WRPERR``, an unaligned one ``PGAERR``, and starting an
operation while ``BSY`` is set sets ``PGSERR`` and is ignored (silicon would stall the bus:
not modelled). Programming can only clear bits: a word becomes ``old & new``. Reads return the
current contents at once (the read stall during an operation is not modelled). The CPU is not
stalled by flash operations (code and vectors assumed in RAM, or a dual-bank part).

Timing: STM32F405xx/STM32F407xx datasheet (DS8626), table "Flash memory programming",
x32 parallelism (VDD 2.7 V to 3.6 V): word programming ``t_prog`` 16 us typical, 100 us max;
16-Kbyte sector erase ``t_ERASE16KB`` 250 ms typical, 500 ms max. The default pages are
sectors 1 and 2 (16 Kbytes at 0x08004000 and 0x08008000).

Power cut at a cycle ``t`` during an operation that started at ``t0`` and lasts ``T``
(``f = (t - t0) / T``, deterministic partial state):

- word program: of the ``k`` bits the program clears (``old & ~new``), the lowest
  ``floor(k * f)`` (bit 0 upwards) are cleared, the others keep their old value;
- page erase: the first ``floor(W * f)`` words of the ``W``-word page read 0xFFFFFFFF, the rest
  keep their old contents.

After a cut the MCU halts; :meth:`Flash.image` gives the contents for the restarted MCU.
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction
from typing import Final, Literal

from firmware_model.mcu._clock import seconds_to_cycles
from firmware_model.mcu._core import Core

KEY1: Final = 0x45670123
KEY2: Final = 0xCDEF89AB

SR_EOP: Final = 1 << 0
SR_WRPERR: Final = 1 << 4
SR_PGAERR: Final = 1 << 5
SR_PGSERR: Final = 1 << 7
SR_BSY: Final = 1 << 16

#: DS8626 "Flash memory programming", x32: (word program, 16-Kbyte sector erase) in seconds.
DS8626_TIMING: Final[dict[str, tuple[Fraction, Fraction]]] = {
    "typical": (Fraction(16, 1_000_000), Fraction(250, 1000)),
    "max": (Fraction(100, 1_000_000), Fraction(500, 1000)),
}


@dataclass(frozen=True)
class FlashLayout:
    """The modelled configuration pages.

    Attributes:
        bases: start address of each page.
        page_bytes: size of every page in bytes (a multiple of 4).
        timing: "typical" or "max" figures of DS8626.
    """

    bases: tuple[int, ...] = (0x0800_4000, 0x0800_8000)
    page_bytes: int = 16 * 1024
    timing: Literal["typical", "max"] = "typical"


class Flash:
    """Configuration flash pages with an STM32F4-style controller."""

    def __init__(
        self, core: Core, exc: int, layout: FlashLayout, image: bytes | None = None
    ) -> None:
        self._core = core
        self._exc = exc
        self.layout = layout
        size = layout.page_bytes
        if size % 4 or size <= 0:
            raise ValueError(f"page_bytes: expected a positive multiple of 4, got {size}")
        if image is None:
            self._pages = [bytearray(b"\xff" * size) for _ in layout.bases]
        else:
            if len(image) != size * len(layout.bases):
                raise ValueError(
                    f"flash image: expected {size * len(layout.bases)} bytes, got {len(image)}"
                )
            self._pages = [
                bytearray(image[i * size : (i + 1) * size]) for i in range(len(layout.bases))
            ]
        program_s, erase_s = DS8626_TIMING[layout.timing]
        hz = core.hclk_hz
        self.program_cycles = seconds_to_cycles(program_s, hz, "ceil")
        # Erase time scales with the page size (DS8626 gives 16 Kbytes).
        self.erase_cycles = seconds_to_cycles(erase_s * Fraction(size, 16 * 1024), hz, "ceil")
        self._locked = True
        self._locked_out = False
        self._key_step = 0
        self._eopie = False
        self._sr = 0
        self._op: tuple[str, int, int, int, int, int] | None = None
        # (kind, page, word index, value, start cycle, end cycle)
        self.operations = 0
        self.errors = 0

    # ---------------------------------------------------------------- registers
    @property
    def keyr(self) -> int:
        """FLASH_KEYR is write-only (reads 0)."""
        return 0

    @keyr.setter
    def keyr(self, value: int) -> None:
        if self._locked_out or not self._locked:
            return
        if self._key_step == 0 and value == KEY1:
            self._key_step = 1
        elif self._key_step == 1 and value == KEY2:
            self._locked = False
            self._key_step = 0
        else:
            self._locked_out = True  # a wrong sequence locks FLASH_CR until reset

    def lock(self) -> None:
        """CR.LOCK = 1."""
        self._locked = True
        self._key_step = 0

    @property
    def locked(self) -> bool:
        """CR.LOCK."""
        return self._locked

    @property
    def eopie(self) -> bool:
        """CR.EOPIE: end-of-operation interrupt enable."""
        return self._eopie

    @eopie.setter
    def eopie(self, value: bool) -> None:
        self._eopie = bool(value)
        self._update_level()

    @property
    def sr(self) -> int:
        """FLASH_SR: EOP, WRPERR, PGAERR, PGSERR, BSY."""
        return self._sr | (SR_BSY if self._op is not None else 0)

    @sr.setter
    def sr(self, value: int) -> None:
        # rc_w1: EOP and the error flags.
        self._sr &= ~(value & (SR_EOP | SR_WRPERR | SR_PGAERR | SR_PGSERR))
        self._update_level()

    # --------------------------------------------------------------- operations
    def _where(self, address: int) -> tuple[int, int]:
        size = self.layout.page_bytes
        for page, base in enumerate(self.layout.bases):
            if base <= address < base + size:
                return page, address - base
        raise ValueError(f"flash address 0x{address:08x} is not in a modelled page")

    def _can_start(self) -> bool:
        if self._locked:
            self._sr |= SR_WRPERR
            self.errors += 1
            return False
        if self._op is not None:
            self._sr |= SR_PGSERR
            self.errors += 1
            return False
        return True

    def erase_page(self, page: int) -> bool:
        """Erase page ``page`` (index into the layout); False if refused (see SR)."""
        if not 0 <= page < len(self._pages):
            raise ValueError(f"flash page: expected 0..{len(self._pages) - 1}, got {page}")
        if not self._can_start():
            return False
        self._begin(("erase", page, 0, 0), self.erase_cycles)
        return True

    def program_word(self, address: int, value: int) -> bool:
        """Program the 32-bit word at ``address``; False if refused (see SR)."""
        page, offset = self._where(address)
        if not 0 <= value <= 0xFFFF_FFFF:
            raise ValueError(f"flash word: expected a 32-bit value, got {value!r}")
        if offset % 4:
            self._sr |= SR_PGAERR
            self.errors += 1
            return False
        if not self._can_start():
            return False
        self._begin(("program", page, offset // 4, value), self.program_cycles)
        return True

    def _begin(self, op: tuple[str, int, int, int], duration: int) -> None:
        start = self._core.now
        self._op = (*op, start, start + duration)
        self.operations += 1
        self._core.schedule(start + duration, self._complete)

    def _complete(self, t: int) -> None:
        op = self._op
        if op is None or op[5] != t:
            return
        kind, page, word, value, _start, _end = op
        if kind == "erase":
            self._pages[page][:] = b"\xff" * self.layout.page_bytes
        else:
            self._write_word(page, word, self._read(page, word) & value)
        self._op = None
        if self._eopie:
            self._sr |= SR_EOP
        self._update_level(t)

    def power_cut(self, t: int) -> None:
        """Apply the documented partial state of an operation interrupted at cycle ``t``."""
        op = self._op
        if op is None:
            return
        kind, page, word, value, start, end = op
        num, den = t - start, end - start
        if kind == "erase":
            words = self.layout.page_bytes // 4
            done = words * num // den
            self._pages[page][: 4 * done] = b"\xff" * (4 * done)
        else:
            old = self._read(page, word)
            clear = old & ~value
            bits = [b for b in range(32) if clear >> b & 1]
            n = len(bits) * num // den
            mask = 0
            for b in bits[:n]:
                mask |= 1 << b
            self._write_word(page, word, old & ~mask)
        self._op = None

    # -------------------------------------------------------------------- reads
    def _read(self, page: int, word: int) -> int:
        return int.from_bytes(self._pages[page][4 * word : 4 * word + 4], "little")

    def _write_word(self, page: int, word: int, value: int) -> None:
        self._pages[page][4 * word : 4 * word + 4] = value.to_bytes(4, "little")

    def read_word(self, address: int) -> int:
        """The 32-bit little-endian word at ``address`` (4-byte aligned)."""
        page, offset = self._where(address)
        if offset % 4:
            raise ValueError(f"flash read: address 0x{address:08x} is not word aligned")
        return self._read(page, offset // 4)

    def read(self, address: int, length: int) -> bytes:
        """``length`` bytes from ``address`` (within one page)."""
        page, offset = self._where(address)
        if offset + length > self.layout.page_bytes:
            raise ValueError("flash read crosses the end of a page")
        return bytes(self._pages[page][offset : offset + length])

    def image(self) -> bytes:
        """The contents of every page, concatenated (to restart an MCU with)."""
        return b"".join(bytes(p) for p in self._pages)

    def _update_level(self, cycle: int | None = None) -> None:
        t = self._core.now if cycle is None else cycle
        self._core.set_level(self._exc, bool(self._eopie and self._sr & SR_EOP), t)
