"""Board wiring, interrupt priorities and build-time options of the positioning board.

The board (an STM32F405/407-class MCU, ``firmware_model.mcu``):

- encoders on GPIO pins 0..3 (X.A, X.B, Y.A, Y.B), which are both EXTI lines 0..3 and the
  inputs of TIM2 (X, CH1/CH2) and TIM3 (Y, CH1/CH2); the ``encoder_mode`` parameter picks EXTI
  decoding or the encoder-mode timers at boot;
- the gyro on USART1 RX (921 600 baud, 8N1), by RXNE interrupts or circular DMA with the
  idle-line interrupt (a build option: ``BoardOptions.gyro_input``);
- the host serial link on USART2 (RX by RXNE interrupt, TX by DMA);
- the host CAN link on CAN1 (1 Mbit/s);
- two flash sectors for the configuration slots, the independent watchdog.

Nothing here depends on the world: these are the facts a firmware engineer writes into the
board support package.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Final, Literal

from firmware_model.mcu import Irq

#: Firmware version reported by ``info`` (major, minor, patch).
FW_VERSION: Final = (1, 0, 0)
#: Default device identifier (the C port reads the 96-bit unique ID and folds it to 32 bits).
DEFAULT_DEVICE_ID: Final = 0x4F505753  # "OPWS"

#: GPIO pins (= EXTI lines) of the encoder channels, in world line order.
PIN_X_A: Final = 0
PIN_X_B: Final = 1
PIN_Y_A: Final = 2
PIN_Y_B: Final = 3
ENCODER_LINES: Final = 0b1111

#: NVIC priorities (0 = highest). Why this order: an encoder edge is lost if its pending bit
#: is still set at the next edge, so EXTI must never wait behind anything; a gyro byte is lost
#: (RXNE mode) if not read within one character (10.9 us at 921 600 baud), so USART1 comes
#: next; so is a command byte on USART2, and the tick's body (the step measured on the C core,
#: up to 4.5k cycles = 27 us with a set_pose, cycles_m4.json) is longer than a character: the
#: host RX handler (tens of cycles) goes above the tick, which then latches its counters at
#: most one request byte late; CAN frames wait in a 3-deep FIFO; transmit refills, the flash
#: state machine and the command handler (PendSV) have no deadline below a millisecond.
PRIO_EXTI: Final = 0
PRIO_GYRO: Final = 1
PRIO_HOST_RX: Final = 2
PRIO_TICK: Final = 3
PRIO_CAN_RX: Final = 4
PRIO_TX: Final = 5
PRIO_FLASH: Final = 6
PRIO_PENDSV: Final = 15

#: Interrupts the firmware uses, with their priorities (for the documentation and tests).
IRQ_PRIORITIES: Final[dict[Irq, int]] = {
    Irq.EXTI0: PRIO_EXTI,
    Irq.EXTI1: PRIO_EXTI,
    Irq.EXTI2: PRIO_EXTI,
    Irq.EXTI3: PRIO_EXTI,
    Irq.USART1: PRIO_GYRO,
    Irq.DMA2_STREAM2: PRIO_GYRO,
    Irq.TIM6_DAC: PRIO_TICK,
    Irq.USART2: PRIO_HOST_RX,
    Irq.CAN1_RX0: PRIO_CAN_RX,
    Irq.DMA1_STREAM6: PRIO_TX,
    Irq.CAN1_TX: PRIO_TX,
    Irq.FLASH: PRIO_FLASH,
    Irq.PENDSV: PRIO_PENDSV,
}

#: Gyro receive DMA ring (bytes). Half of it (512 bytes, 14 frames) must be drained within
#: 5.6 ms at 921 600 baud: the idle line does it after every frame, the half/complete
#: transfer interrupts cover a gyro that streams without gaps.
GYRO_DMA_BYTES: Final = 1024
#: Serial transmit ring (bytes) and the part of it only replies may use, so that a stream
#: that saturates the link never starves the command replies.
TX_RING_BYTES: Final = 1024
TX_REPLY_RESERVE: Final = 160
#: CAN frames waiting for a mailbox (software queue behind the three hardware mailboxes), and
#: the places only replies may use (the longest reply, info, is 36 bytes: 5 tunnel frames).
CAN_QUEUE_FRAMES: Final = 32
CAN_REPLY_RESERVE: Final = 10
#: Requests parsed but not yet handled (each slot holds one frame of up to 74 bytes).
REQUEST_QUEUE: Final = 8
#: TIM6 ticks between two housekeeping runs of PendSV (watchdog reload).
HOUSEKEEPING_TICKS: Final = 50
#: IWDG: prescaler /16 (PR = 2) and reload 500: 500 * 16 / 32 kHz = 250 ms without a reload.
IWDG_PR: Final = 2
IWDG_RLR: Final = 500
#: A gyro that has sent no valid frame this long after boot puts the device in FAULT.
BOOT_GYRO_WAIT_MS: Final = 1000


class Link(enum.StrEnum):
    """Where the firmware streams (and a request came from): USART2 or CAN1."""

    SERIAL = "serial"
    CAN = "can"


@dataclass(frozen=True)
class BoardOptions:
    """Build-time options of the firmware image (not configuration parameters).

    Attributes:
        link: where the pose stream goes: ``serial`` (USART2) or ``can`` (CAN1). Requests are
            accepted on both and answered on the link they came on.
        gyro_input: ``dma`` (circular DMA + idle-line interrupt) or ``rxne`` (one interrupt
            per byte).
        host_baud: USART2 baud rate.
        gyro_baud: USART1 baud rate (the gyro's).
        can_bitrate: CAN1 bit rate, bit/s.
        timer_filter: TIMx_CCMR1.ICxF of the encoder-mode timers (5: fDTS/2, N = 8, rejects
            pulses shorter than 190 ns at 168 MHz).
        watchdog: start the independent watchdog at boot.
        device_id: the ``info.device_id`` value.
    """

    link: Link = Link.SERIAL
    gyro_input: Literal["dma", "rxne"] = "dma"
    host_baud: int = 921_600
    gyro_baud: int = 921_600
    can_bitrate: int = 1_000_000
    timer_filter: int = 5
    watchdog: bool = True
    device_id: int = DEFAULT_DEVICE_ID

    def __post_init__(self) -> None:
        try:
            object.__setattr__(self, "link", Link(self.link))
        except ValueError:
            raise ValueError(f"link: expected serial or can, got {self.link!r}") from None
        if self.gyro_input not in ("dma", "rxne"):
            raise ValueError(f"gyro_input: expected dma or rxne, got {self.gyro_input!r}")
        if not 0 <= self.timer_filter <= 15:
            raise ValueError(f"timer_filter: expected 0..15, got {self.timer_filter!r}")
        if not 0 <= self.device_id <= 0xFFFFFFFF:
            raise ValueError(f"device_id: expected a uint32, got {self.device_id!r}")
