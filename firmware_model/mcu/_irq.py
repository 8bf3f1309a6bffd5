"""Interrupt numbers of the modelled STM32F405/407 (RM0090, vector table).

Negative numbers are Cortex-M system exceptions (``IRQn_Type`` convention of CMSIS). The
exception number, which breaks ties between pending interrupts of equal priority (lower
wins), is ``irq + 16``.
"""

from __future__ import annotations

from enum import IntEnum
from typing import Final


class Irq(IntEnum):
    """Interrupt request numbers (CMSIS ``IRQn``) of the modelled sources."""

    PENDSV = -2
    SYSTICK = -1
    FLASH = 4
    EXTI0 = 6
    EXTI1 = 7
    EXTI2 = 8
    EXTI3 = 9
    EXTI4 = 10
    DMA1_STREAM5 = 16
    DMA1_STREAM6 = 17
    CAN1_TX = 19
    CAN1_RX0 = 20
    EXTI9_5 = 23
    TIM2 = 28
    TIM3 = 29
    USART1 = 37
    USART2 = 38
    EXTI15_10 = 40
    TIM6_DAC = 54
    DMA2_STREAM2 = 58
    DMA2_STREAM7 = 70


#: Number of exception slots (16 system exceptions + 82 STM32F407 interrupts).
N_EXCEPTIONS: Final = 16 + 82


def exti_irq(line: int) -> Irq:
    """The NVIC interrupt that EXTI ``line`` (0..15) raises."""
    if not 0 <= line <= 15:
        raise ValueError(f"EXTI line: expected 0..15, got {line}")
    if line <= 4:
        return Irq(Irq.EXTI0 + line)
    return Irq.EXTI9_5 if line <= 9 else Irq.EXTI15_10


def irq_name(irq: int) -> str:
    """Readable name of interrupt number ``irq``."""
    try:
        return Irq(irq).name
    except ValueError:
        return f"IRQ{irq}"
