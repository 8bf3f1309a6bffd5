"""USART receive (RXNE, overrun, framing error, idle line, DMA) and paced transmit."""

from __future__ import annotations

import numpy as np
import pytest

from firmware_model.mcu import (
    CR1_IDLEIE,
    CR1_RE,
    CR1_RXNEIE,
    CR1_TE,
    CR1_UE,
    CR3_DMAR,
    CR3_DMAT,
    FLAG_HTIF,
    FLAG_TCIF,
    SR_FE,
    SR_IDLE,
    SR_ORE,
    SR_RXNE,
    SR_TC,
    SR_TXE,
    Irq,
    Mcu,
    McuConfig,
    McuError,
    ScheduleError,
    handler_spans,
)

C1 = 1820  # USART1 character at 921 600 baud: BRR 91 on 84 MHz APB2 -> 182 CPU cycles/bit


def usart1(trace: bool = True) -> Mcu:
    mcu = Mcu(McuConfig(trace=trace))
    assert mcu.usart1.set_baud(921_600) == 84_000_000 // 91
    return mcu


def test_baud_rate_register_and_character_time() -> None:
    mcu = usart1()
    assert (mcu.usart1.brr, mcu.usart1.bit_cycles, mcu.usart1.char_cycles) == (91, 182, C1)
    mcu.usart2.set_baud(921_600)  # APB1 at 42 MHz: 45.57 -> 46
    assert (mcu.usart2.brr, mcu.usart2.char_cycles) == (46, 10 * 46 * 4)
    with pytest.raises(ValueError):
        mcu.usart1.set_baud(10_000_000)


def test_rxne_interrupt_per_byte_reads_each_byte() -> None:
    mcu = usart1()
    got: list[tuple[int, int]] = []

    def on_rx() -> int:
        if mcu.usart1.sr & SR_RXNE:
            got.append((mcu.now, mcu.usart1.dr))
        return 30

    mcu.usart1.cr1 = CR1_UE | CR1_RE | CR1_RXNEIE
    mcu.nvic.set_handler(Irq.USART1, on_rx, 3)
    cyc = 5000 + C1 * np.arange(1, 6)
    mcu.usart1.schedule_rx(cyc, [10, 20, 30, 40, 50])
    mcu.run_until(20_000)
    assert got == [(int(c) + 12, v) for c, v in zip(cyc, [10, 20, 30, 40, 50], strict=True)]
    assert mcu.usart1.overruns == 0
    assert mcu.usart1.rx_bytes == 5


def test_byte_not_read_within_one_character_is_an_overrun() -> None:
    mcu = usart1()
    got: list[int] = []

    def on_rx() -> int:
        sr = mcu.usart1.sr
        got.append(mcu.usart1.dr)
        assert sr & SR_RXNE
        return 30

    mcu.usart1.cr1 = CR1_UE | CR1_RE | CR1_RXNEIE
    mcu.nvic.set_handler(Irq.USART1, on_rx, 3)
    mcu.nvic.set_handler(Irq.PENDSV, lambda: 3 * C1, 0)  # a long higher-priority job
    mcu.run_until(4000)
    mcu.nvic.set_pending(Irq.PENDSV)  # busy from 4012 to 4012 + 3 C1 = 9472
    cyc = 5000 + C1 * np.arange(4)
    mcu.usart1.schedule_rx(cyc, [1, 2, 3, 4])
    mcu.run_until(20_000)
    # Bytes 2 (6820) and 3 (8640) complete while byte 1 waits in DR: lost. The handler reads
    # byte 1 at 9478 (tail-chained); byte 4 (10460) comes after that read.
    assert mcu.usart1.overruns == 2
    assert got[0] == 1
    assert 4 in got and 2 not in got and 3 not in got
    assert mcu.stats().usart_overruns["USART1"] == 2


def test_overrun_flag_clears_by_sr_then_dr_read() -> None:
    mcu = usart1()
    mcu.usart1.cr1 = CR1_UE | CR1_RE
    mcu.usart1.schedule_rx([1000, 1000 + C1], [0x55, 0xAA])
    mcu.run_until(1000 + C1 + 1)
    sr = mcu.usart1.sr
    assert sr & SR_ORE and sr & SR_RXNE
    assert mcu.usart1.dr == 0x55  # the byte in DR is kept, the new one is lost
    assert not mcu.usart1.sr & (SR_ORE | SR_RXNE)


def test_framing_error_flag() -> None:
    mcu = usart1()
    mcu.usart1.cr1 = CR1_UE | CR1_RE
    mcu.usart1.schedule_rx([1000, 1000 + 2 * C1], [1, 2], errors=[0, 1])
    mcu.run_until(1001)
    assert not mcu.usart1.sr & SR_FE
    mcu.usart1.dr  # noqa: B018 - the SR-DR read sequence
    mcu.run_until(1001 + 2 * C1)
    assert mcu.usart1.sr & SR_FE
    assert mcu.usart1.dr == 2
    assert mcu.usart1.framing_errors == 1
    assert not mcu.usart1.sr & SR_FE


@pytest.mark.parametrize("n", [36, 100])  # gaps found in a plain loop (a frame) and in numpy
def test_idle_line_one_character_after_the_last_stop_bit(n: int) -> None:
    mcu = usart1()
    idle_at: list[int] = []

    def on_usart() -> int:
        sr = mcu.usart1.sr
        if sr & SR_IDLE:
            idle_at.append(mcu.now)
        mcu.usart1.dr  # noqa: B018 - clears RXNE and IDLE
        return 40

    mcu.usart1.cr1 = CR1_UE | CR1_RE | CR1_IDLEIE
    mcu.nvic.set_handler(Irq.USART1, on_usart, 3)
    burst = 10_000 + C1 * np.arange(1, n + 1)
    burst2 = burst[-1] + 200_000 + C1 * np.arange(1, 4)
    mcu.usart1.schedule_rx(np.concatenate((burst, burst2)), np.arange(n + 3) % 256)
    mcu.run_until(int(burst2[-1]) + 200_000)
    assert idle_at == [int(burst[-1]) + C1 + 12, int(burst2[-1]) + C1 + 12]


def test_a_start_bit_exactly_one_character_later_is_no_idle_line() -> None:
    mcu = usart1()
    mcu.usart1.cr1 = CR1_UE | CR1_RE
    mcu.usart1.schedule_rx([1000], [1])
    mcu.usart1.schedule_rx([1000 + 2 * C1 - 1], [2])  # start bit at 1000 + C1 - 1
    mcu.run_until(1000 + 2 * C1 - 1)
    assert not mcu.usart1.sr & SR_IDLE


def test_byte_scheduled_after_its_idle_decision_is_refused() -> None:
    mcu = usart1()
    mcu.usart1.cr1 = CR1_UE | CR1_RE
    mcu.usart1.schedule_rx([1000], [1])
    mcu.run_until(1000 + C1 + 10)  # idle decided at 1000 + C1
    with pytest.raises(ScheduleError, match="idle-line"):
        mcu.usart1.schedule_rx([1000 + 2 * C1 - 5], [2])
    with pytest.raises(ScheduleError):
        mcu.usart1.schedule_rx([900], [2])


@pytest.mark.parametrize("n", [3, 200])  # checked in Python (a gyro frame) and in numpy
@pytest.mark.parametrize("bad", [0, 1])  # a repeated cycle, a cycle going back
def test_byte_cycles_out_of_order_are_refused_and_nothing_is_scheduled(n: int, bad: int) -> None:
    mcu = usart1()
    mcu.usart1.cr1 = CR1_UE | CR1_RE
    cyc = 1000 + C1 * np.arange(n, dtype=np.int64)
    cyc[n // 2] = cyc[n // 2 - 1] - bad
    with pytest.raises(ScheduleError, match="strictly increasing"):
        mcu.usart1.schedule_rx(cyc, np.zeros(n, np.uint8))
    mcu.usart1.schedule_rx(cyc[: n // 2], np.arange(n // 2) % 256)  # the good part is taken
    mcu.run_until(int(cyc[n // 2 - 1]) + 1)
    assert mcu.usart1.rx_bytes + mcu.usart1.overruns == n // 2


def test_circular_dma_with_half_and_complete_interrupts() -> None:
    mcu = usart1()
    buf = bytearray(72)
    flags_at: list[tuple[int, int, int]] = []
    dma = mcu.usart1.rx_dma

    def on_dma() -> int:
        flags_at.append((mcu.now, dma.flags, dma.ndtr))
        dma.clear_flags(FLAG_HTIF | FLAG_TCIF)
        return 50

    mcu.usart1.cr3 = CR3_DMAR
    dma.start_rx(buf, circular=True)
    dma.configure_interrupts(half=True, complete=True)
    mcu.usart1.cr1 = CR1_UE | CR1_RE
    mcu.nvic.set_handler(Irq.DMA2_STREAM2, on_dma, 2)
    cyc = 3000 + C1 * np.arange(1, 101)
    vals = (np.arange(100) * 7) % 256
    mcu.usart1.schedule_rx(cyc, vals)
    mcu.run_until(int(cyc[-1]) + 100)
    assert flags_at == [
        (int(cyc[35]) + 12, FLAG_HTIF, 36),
        (int(cyc[71]) + 12, FLAG_TCIF, 72),
    ]
    expect = bytearray(vals[72:100].astype(np.uint8).tobytes()) + bytearray(
        vals[28:72].astype(np.uint8).tobytes()
    )
    assert buf == expect
    assert dma.ndtr == 72 - 28
    assert mcu.usart1.overruns == 0


def test_dma_memory_is_current_for_a_reader_without_dma_interrupts() -> None:
    mcu = usart1(trace=False)
    buf = bytearray(16)
    mcu.usart1.cr3 = CR3_DMAR
    mcu.usart1.rx_dma.start_rx(buf)
    mcu.usart1.cr1 = CR1_UE | CR1_RE
    cyc = 1000 + C1 * np.arange(10)
    mcu.usart1.schedule_rx(cyc, np.arange(1, 11))
    mcu.run_until(int(cyc[4]) + 1)
    assert mcu.usart1.rx_dma.ndtr == 11
    assert buf[:5] == bytes([1, 2, 3, 4, 5]) and buf[5:] == bytes(11)


def test_dma_transmit_is_paced_back_to_back() -> None:
    mcu = Mcu()
    u = mcu.usart2
    u.set_baud(921_600)
    c = u.char_cycles
    u.cr1 = CR1_UE | CR1_TE
    u.cr3 = CR3_DMAT
    mcu.run_until(1000)
    data = bytes(range(40, 50))
    u.start_tx_dma(data)
    with pytest.raises(McuError, match="running"):
        u.start_tx_dma(b"x")
    mcu.run_until(1000 + 5 * c + 1)
    cyc, out = u.drain_tx()
    assert out == data[:5] and cyc.tolist() == [1000 + c * k for k in range(1, 6)]
    assert not u.sr & SR_TC
    mcu.run_until(1000 + 10 * c + 1)
    cyc, out = u.drain_tx()
    assert out == data[5:] and cyc.tolist() == [1000 + c * k for k in range(6, 11)]
    assert u.sr & SR_TC and u.sr & SR_TXE
    assert u.tx_dma.flags & FLAG_TCIF and u.tx_dma.flags & FLAG_HTIF
    assert u.tx_dma.ndtr == 0


def test_dma_complete_flag_when_the_last_byte_enters_dr() -> None:
    mcu = Mcu(McuConfig(trace=True))
    u = mcu.usart2
    u.set_baud(921_600)
    c = u.char_cycles
    u.cr1 = CR1_UE | CR1_TE
    u.cr3 = CR3_DMAT
    u.tx_dma.configure_interrupts(complete=True)

    def on_dma() -> int:
        u.tx_dma.clear_flags(FLAG_TCIF)
        return 20

    mcu.nvic.set_handler(Irq.DMA1_STREAM6, on_dma, 4)
    mcu.run_until(500)
    u.start_tx_dma(bytes(8))
    mcu.run_until(500 + 9 * c)
    # Byte 7 is written to DR when byte 6 enters the shift register, at 500 + 6 c.
    assert handler_spans(mcu.trace, Irq.DMA1_STREAM6) == [(500 + 6 * c + 12, 500 + 6 * c + 32)]


def test_cpu_writes_to_dr_wait_for_the_shift_register() -> None:
    mcu = Mcu()
    u = mcu.usart2
    u.set_baud(115_200)
    c = u.char_cycles
    u.cr1 = CR1_UE | CR1_TE
    u.dr = 0x41  # straight into the shift register
    assert u.sr & SR_TXE
    u.dr = 0x42  # waits in DR
    assert not u.sr & SR_TXE
    u.dr = 0x43  # DR still full: replaces 0x42
    assert u.tx_overwrites == 1
    mcu.run_until(2 * c + 1)
    cyc, out = u.drain_tx()
    assert out == b"\x41\x43" and cyc.tolist() == [c, 2 * c]
