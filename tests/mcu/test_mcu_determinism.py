"""Identical inputs give identical cycle-by-cycle traces, with or without the fast path."""

from __future__ import annotations

import itertools
from typing import Any

import numpy as np
from mcu_fixtures import decoder_mcu, quadrature_edges

from firmware_model.mcu import (
    CR1_IDLEIE,
    CR1_RE,
    CR1_TE,
    CR1_UE,
    CR3_DMAR,
    CR3_DMAT,
    IER_FMPIE0,
    IER_TMEIE,
    KEY1,
    KEY2,
    RF0R_RFOM0,
    TSR_RQCP,
    CanFrame,
    Irq,
)


def scenario(seed: int, fast: bool) -> dict[str, Any]:
    """Encoder edges, a 1 kHz tick that sends a frame on USART2 (DMA) and CAN, gyro bytes
    by DMA with the idle-line interrupt, host CAN commands, and a flash write."""
    rng = np.random.Generator(np.random.PCG64(seed))
    mcu, dec = decoder_mcu(fast=fast)
    rx = bytearray(72)
    u1, u2, can = mcu.usart1, mcu.usart2, mcu.can1
    u1.set_baud(921_600)
    u2.set_baud(921_600)
    u1.cr3 = CR3_DMAR
    u1.rx_dma.start_rx(rx)
    u1.cr1 = CR1_UE | CR1_RE | CR1_IDLEIE
    u2.cr1 = CR1_UE | CR1_TE
    u2.cr3 = CR3_DMAT
    can.set_bitrate(1_000_000)
    can.accept_all()
    can.ier = IER_TMEIE | IER_FMPIE0
    mcu.flash.keyr = KEY1
    mcu.flash.keyr = KEY2
    got_rx: list[bytes] = []

    def on_tick() -> int:
        mcu.tim6.sr = 0
        frame = bytes([mcu.now % 251, *(c & 0xFF for c in dec.count), len(got_rx) % 256])
        mcu.cpu.at_end(lambda: u2.start_tx_dma(frame))
        can.transmit(CanFrame(0x100 + (dec.count[0] & 0xF), frame[:8]))
        mcu.nvic.set_pending(Irq.PENDSV)
        return 900

    def on_idle() -> int:
        u1.sr  # noqa: B018 - SR then DR read clears IDLE
        u1.dr  # noqa: B018
        got_rx.append(bytes(rx))
        return 250

    def on_can_tx() -> int:
        can.tsr = TSR_RQCP[0] | TSR_RQCP[1] | TSR_RQCP[2]
        return 40

    def on_can_rx() -> int:
        frame = can.read_fifo0()
        can.rf0r = RF0R_RFOM0
        mcu.flash.program_word(0x0800_4000 + 4 * frame.data[0], 0x1234_0000 + frame.data[0])
        return 120

    def background() -> int:
        mcu.iwdg.kr = 0xAAAA
        return 2000

    mcu.tim6.configure(psc=83, arr=999)
    mcu.tim6.dier = 1
    mcu.nvic.set_handler(Irq.TIM6_DAC, on_tick, 2)
    mcu.nvic.set_handler(Irq.USART1, on_idle, 3)
    mcu.nvic.set_handler(Irq.CAN1_TX, on_can_tx, 4)
    mcu.nvic.set_handler(Irq.CAN1_RX0, on_can_rx, 4)
    mcu.nvic.set_handler(Irq.PENDSV, background, 15)
    mcu.tim6.start()
    cyc, lines, levels = quadrature_edges(rng, 6000, 1200, 1190)
    char = u1.char_cycles
    frames = 5000 + 168_000 * np.arange(6)
    bcyc = (frames[:, None] + char * np.arange(1, 37)[None, :]).ravel()
    bval = rng.integers(0, 256, bcyc.size)
    for k in range(1, 5):
        can.inject(k * 200_000 + int(rng.integers(0, 1000)), CanFrame(0x600, bytes([k])))
    tx_bytes = b""
    tx_cycles: list[int] = []
    can_out = []
    end = int(cyc[-1]) + 1000
    bounds = [*range(0, end, 168_000), end]
    for a, b in itertools.pairwise(bounds):
        i, j = np.searchsorted(cyc, [a, b])
        mcu.gpio.schedule_edges(cyc[i:j], lines[i:j], levels[i:j])
        i, j = (
            np.searchsorted(bcyc, [a + char, b + char])
            if a
            else np.searchsorted(bcyc, [0, b + char])
        )
        u1.schedule_rx(bcyc[i:j], bval[i:j])
        mcu.run_until(b)
        c, d = u2.drain_tx()
        tx_cycles += c.tolist()
        tx_bytes += d
        can_out += can.drain_tx()
    return {
        "trace": list(mcu.trace),
        "log": list(dec.log or []),
        "stats": mcu.stats(),
        "tx": (tx_cycles, tx_bytes),
        "can": can_out,
        "rx": got_rx,
        "flash": mcu.flash.image(),
    }


def test_identical_inputs_give_identical_traces() -> None:
    a = scenario(7, fast=True)
    b = scenario(7, fast=True)
    assert a == b
    assert len(a["trace"]) > 20_000
    assert a["tx"][1] and a["can"] and a["rx"]
    assert a["stats"].irqs["CAN1_RX0"].count == 4


def test_fast_path_and_scalar_kernel_give_the_same_trace() -> None:
    fast = scenario(11, fast=True)
    scalar = scenario(11, fast=False)
    assert fast["trace"] == scalar["trace"]
    for key in ("log", "tx", "can", "rx", "flash"):
        assert fast[key] == scalar[key], key
    assert fast["stats"].irqs == scalar["stats"].irqs
    assert fast["stats"].busy_cycles == scalar["stats"].busy_cycles
    assert fast["stats"].fast_path_edges > 3000 and scalar["stats"].fast_path_edges == 0


def test_different_inputs_give_different_traces() -> None:
    assert scenario(1, fast=True)["trace"] != scenario(2, fast=True)["trace"]
