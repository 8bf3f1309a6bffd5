"""Quadrature encoder decoding: the x4 state machine (EXTI mode) and the 16-bit timer unwrap.

Both decoders give a hardware-sense int32 counter (wrapping); the per-axis direction
(``dir_x``/``dir_y``) and counts per revolution are applied by the odometry core, which takes
the two counters latched at the same instant every step.

AB state: ``ab = (A << 1) | B``. Forward (+1) is A leading B, the Gray sequence
00 -> 10 -> 11 -> 01 -> 00 (ab 0 -> 2 -> 3 -> 1 -> 0); the reverse sequence counts -1. No
change counts 0 (an interrupt whose edge was undone by the time the pins were read). A change
of both bits (0 <-> 3, 1 <-> 2) is an *illegal* transition: an edge was lost or a glitch was
seen; it is counted in ``illegal`` and never turned into counts; the state follows the pins.

Every handler-facing method returns its cycle cost on a Cortex-M4 (``_costs``).
"""

from __future__ import annotations

from typing import Final

from firmware_model.firmware import _costs
from firmware_model.firmware._intmath import MASK16, wrap_i16, wrap_i32

#: Result of :func:`quad_step` for a transition that changes both A and B.
ILLEGAL: Final = 2


def _build_table() -> tuple[int, ...]:
    forward = (0, 2, 3, 1)  # ab sequence for +1 steps
    table = [ILLEGAL] * 16
    for pos, prev in enumerate(forward):
        table[prev << 2 | prev] = 0
        table[prev << 2 | forward[(pos + 1) % 4]] = 1
        table[prev << 2 | forward[(pos - 1) % 4]] = -1
    return tuple(table)


#: ``QUAD_TABLE[prev << 2 | new]`` is +1, -1, 0 or ILLEGAL (a const int8_t[16] in C).
QUAD_TABLE: Final[tuple[int, ...]] = _build_table()


def quad_step(prev_ab: int, new_ab: int) -> int:
    """+1, -1, 0 or :data:`ILLEGAL` for the AB transition ``prev_ab -> new_ab`` (each 0..3)."""
    if not (0 <= prev_ab <= 3 and 0 <= new_ab <= 3):
        raise ValueError(f"AB states must be 0..3, got {prev_ab!r} -> {new_ab!r}")
    return QUAD_TABLE[prev_ab << 2 | new_ab]


class QuadratureDecoder:
    """x4 decoder fed by the EXTI handler with the AB pins it read after each edge.

    Attributes:
        count: hardware-sense counter (int32, wraps).
        state: last AB state seen (0..3).
        illegal: illegal transitions seen (both bits changed).
        still: interrupts that found the pins unchanged (count 0).
    """

    def __init__(self, ab: int = 0, count: int = 0) -> None:
        if not 0 <= ab <= 3:
            raise ValueError(f"AB state must be 0..3, got {ab!r}")
        self.state = ab
        self.count = wrap_i32(count)
        self.illegal = 0
        self.still = 0

    def edge(self, ab: int) -> int:
        """Take the AB pins read after an edge interrupt; return the cycles this took.

        Raises:
            ValueError: ``ab`` is not 0..3.
        """
        if not 0 <= ab <= 3:
            raise ValueError(f"AB state must be 0..3, got {ab!r}")
        step = QUAD_TABLE[self.state << 2 | ab]
        self.state = ab
        if step == ILLEGAL:
            self.illegal += 1
            return _costs.QUAD_EDGE_ILLEGAL.cycles
        if step == 0:
            self.still += 1
        else:
            self.count = wrap_i32(self.count + step)
        return _costs.QUAD_EDGE.cycles


def unwrap16(prev: int, now: int) -> int:
    """Signed change of a 16-bit up/down counter read twice: ``(int16_t)(now - prev)``.

    Exact while the true change between the two reads is within -32768..32767.
    """
    return wrap_i16(now - prev)


class TimerUnwrapper:
    """Encoder-mode timer (TIMx_CNT, 16 bits) read every step and extended to an int32 counter.

    Attributes:
        count: hardware-sense counter (int32, wraps).
        last: last raw 16-bit reading.
    """

    def __init__(self, first_reading: int = 0, count: int = 0) -> None:
        if not 0 <= first_reading <= MASK16:
            raise ValueError(f"timer reading must be 0..65535, got {first_reading!r}")
        self.last = first_reading
        self.count = wrap_i32(count)

    def read(self, reading: int) -> int:
        """Take one 16-bit counter reading; return the cycles this took.

        Raises:
            ValueError: ``reading`` is not 0..65535.
        """
        if not 0 <= reading <= MASK16:
            raise ValueError(f"timer reading must be 0..65535, got {reading!r}")
        self.count = wrap_i32(self.count + wrap_i16(reading - self.last))
        self.last = reading
        return _costs.TIMER_READ.cycles
