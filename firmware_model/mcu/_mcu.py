"""The assembled STM32F405/407-class microcontroller model and its firmware-facing facades."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from firmware_model.mcu._basic_timer import BasicTimer
from firmware_model.mcu._batch import ExtiBatchHandler, ExtiBatchPath
from firmware_model.mcu._can import BxCan
from firmware_model.mcu._clock import ClockTree
from firmware_model.mcu._core import NEVER, Core, Handler
from firmware_model.mcu._dma import DmaStream
from firmware_model.mcu._encoder import EncoderTimer
from firmware_model.mcu._errors import McuError, ScheduleError
from firmware_model.mcu._flash import Flash, FlashLayout
from firmware_model.mcu._gpio import Exti, Gpio
from firmware_model.mcu._irq import Irq, irq_name
from firmware_model.mcu._iwdg import Iwdg
from firmware_model.mcu._stats import IrqStats, McuStats
from firmware_model.mcu._trace import TraceRecord
from firmware_model.mcu._usart import Usart


@dataclass(frozen=True)
class McuConfig:
    """Board-level configuration of the model.

    Attributes:
        clock: HCLK and APB prescalers (default 168 MHz, APB1 = /4, APB2 = /2).
        lsi_hz: LSI oscillator frequency clocking the IWDG.
        flash: the configuration pages and their timing profile.
        tim2_pins: GPIO pins wired to TIM2 CH1 and CH2.
        tim3_pins: GPIO pins wired to TIM3 CH1 and CH2.
        trace: record a CPU/NVIC trace (:attr:`Mcu.trace`).
        fast: allow the batched EXTI fast path (results are identical either way).
    """

    clock: ClockTree = field(default_factory=ClockTree)
    lsi_hz: int = 32_000
    flash: FlashLayout = field(default_factory=FlashLayout)
    tim2_pins: tuple[int, int] = (0, 1)
    tim3_pins: tuple[int, int] = (2, 3)
    trace: bool = False
    fast: bool = True


class Nvic:
    """NVIC and system-handler configuration: handlers, priorities, enables, pending bits."""

    def __init__(self, core: Core) -> None:
        self._core = core

    @staticmethod
    def _exc(irq: int) -> int:
        if irq not in Irq._value2member_map_:
            raise ValueError(f"unknown or unmodelled IRQ {irq!r}")
        return int(irq) + 16

    def set_handler(
        self,
        irq: int,
        handler: Handler,
        priority: int,
        *,
        batch: ExtiBatchHandler | None = None,
        enable: bool = True,
    ) -> None:
        """Register ``handler`` (returns its cycle cost) for ``irq`` at ``priority`` (0..15).

        ``batch`` is the vectorised form of an EXTI0..EXTI4 handler for the fast path.
        """
        exc = self._exc(irq)
        if batch is not None and not Irq.EXTI0 <= irq <= Irq.EXTI4:
            raise ValueError("a batch form is only supported for EXTI0..EXTI4 handlers")
        self._core.set_handler(exc, handler, batch)
        self._core.set_priority(exc, priority)
        if enable:
            self._core.set_enabled(exc, True)

    def set_priority(self, irq: int, priority: int) -> None:
        """NVIC_IPR / SHPR: 0 (highest) .. 15 (lowest)."""
        self._core.set_priority(self._exc(irq), priority)

    def priority(self, irq: int) -> int:
        return self._core._prio[self._exc(irq)]

    def enable(self, irq: int) -> None:
        """NVIC_ISER."""
        self._core.set_enabled(self._exc(irq), True)

    def disable(self, irq: int) -> None:
        """NVIC_ICER."""
        self._core.set_enabled(self._exc(irq), False)

    def set_pending(self, irq: int) -> None:
        """Software trigger: NVIC_ISPR / NVIC_STIR, or ICSR.PENDSVSET for PendSV."""
        self._core.pend(self._exc(irq), self._core.now)

    def clear_pending(self, irq: int) -> None:
        """NVIC_ICPR / ICSR.PENDSVCLR."""
        self._core.unpend(self._exc(irq))

    def is_pending(self, irq: int) -> bool:
        return self._exc(irq) in self._core._pending

    def is_active(self, irq: int) -> bool:
        return self._core.is_active(self._exc(irq))


class Cpu:
    """The running handler's view of the CPU: deferred writes and interrupt masking."""

    def __init__(self, core: Core) -> None:
        self._core = core

    def after(self, body_cycles: int, fn: Callable[[], None]) -> None:
        """Run ``fn`` (a register write) ``body_cycles`` into the running handler's body."""
        self._core.after(body_cycles, fn)

    def at_end(self, fn: Callable[[], None]) -> None:
        """Run ``fn`` at the end of the running handler's body, before its exit."""
        self._core.at_end(fn)

    @property
    def primask(self) -> bool:
        """PRIMASK (``__disable_irq``): masks every configurable-priority interrupt."""
        return self._core._primask

    @primask.setter
    def primask(self, value: bool) -> None:
        self._core.set_primask(bool(value))

    @property
    def basepri(self) -> int:
        """BASEPRI: interrupts of this priority or lower (number >=) are masked; 0: none."""
        b = self._core._basepri
        return 0 if b >= 256 else b

    @basepri.setter
    def basepri(self, value: int) -> None:
        if not 0 <= value <= 15:
            raise ValueError(f"BASEPRI: expected 0..15, got {value!r}")
        self._core.set_basepri(value)


class Mcu:
    """An STM32F405/407-class MCU: Cortex-M4 exception timing and the peripherals below.

    Peripherals: ``gpio`` + ``exti`` (16 input pins), ``tim2``/``tim3`` (encoder mode),
    ``tim6`` (basic timer), ``usart1``/``usart2`` (with DMA streams), ``can1``, ``flash``
    (configuration pages), ``iwdg``. Time is in CPU cycles; see ``docs/mcu.md``.

    Args:
        config: board configuration (default: 168 MHz, encoders on pins 0..3).
        flash_image: contents of the flash pages to start with (after a restart).
    """

    def __init__(self, config: McuConfig | None = None, *, flash_image: bytes | None = None):
        cfg = config or McuConfig()
        self.config = cfg
        self.clock = cfg.clock
        core = Core(cfg.clock.hclk_hz, trace=cfg.trace)
        core.batch_enabled = cfg.fast
        self._core = core
        self.nvic = Nvic(core)
        self.cpu = Cpu(core)
        self.gpio = Gpio(core)
        self.exti = Exti(core, self.gpio)
        self.exti.batch_path = ExtiBatchPath(core, self.exti)
        core.flushers.append(self.exti.batch_path.flush)
        core.pins = self.exti
        clk = cfg.clock
        self.tim2 = EncoderTimer(core, self.gpio, "TIM2", cfg.tim2_pins, 32, clk.timer_div(1))
        self.tim3 = EncoderTimer(core, self.gpio, "TIM3", cfg.tim3_pins, 16, clk.timer_div(1))
        self.tim6 = BasicTimer(core, "TIM6", Irq.TIM6_DAC + 16, clk.timer_div(1))
        self.usart1 = Usart(
            core,
            "USART1",
            Irq.USART1 + 16,
            clk.apb2_div,
            DmaStream(core, "DMA2_Stream2", Irq.DMA2_STREAM2 + 16, "rx"),
            DmaStream(core, "DMA2_Stream7", Irq.DMA2_STREAM7 + 16, "tx"),
        )
        self.usart2 = Usart(
            core,
            "USART2",
            Irq.USART2 + 16,
            clk.apb1_div,
            DmaStream(core, "DMA1_Stream5", Irq.DMA1_STREAM5 + 16, "rx"),
            DmaStream(core, "DMA1_Stream6", Irq.DMA1_STREAM6 + 16, "tx"),
        )
        self.can1 = BxCan(core, "CAN1", Irq.CAN1_TX + 16, Irq.CAN1_RX0 + 16, clk.apb1_div)
        self.flash = Flash(core, Irq.FLASH + 16, cfg.flash, flash_image)
        self.iwdg = Iwdg(core, cfg.lsi_hz)

    # --------------------------------------------------------------------- time
    @property
    def now(self) -> int:
        """The current cycle (inside a handler: the cycle it started or a deferred write's)."""
        return self._core.now

    def run_until(self, cycle: int) -> int:
        """Process every event before ``cycle``; returns the new current cycle.

        Inputs for the cycles ``now .. cycle-1`` must be scheduled first. Returns early (at
        the halt cycle) if the MCU halts.

        Raises:
            McuHalted: the MCU had already halted.
        """
        return self._core.run(cycle)

    def run_for(self, cycles: int) -> int:
        """``run_until(now + cycles)``."""
        return self._core.run(self._core.now + cycles)

    def run_until_idle(self, limit: int | None = None) -> int:
        """Run until the CPU next goes back to sleep; returns that cycle.

        Returns at once if the CPU is asleep with nothing it can take.

        Args:
            limit: give up at this cycle (default: one simulated second from now).

        Raises:
            McuError: the CPU was still busy at ``limit``.
        """
        core = self._core
        if core._cpu_next == NEVER and not any(
            core._enabled[e] and core._prio[e] < core._mask for e in core._pending
        ):
            return core.now
        until = core.now + core.hclk_hz if limit is None else limit
        stop = core.run(until, stop_on_sleep=True)
        if core._cpu_next != NEVER and core.halted is None:
            raise McuError(f"run_until_idle: the CPU was still busy at cycle {until}")
        return stop

    # ------------------------------------------------------------------- faults
    def power_cut(self, cycle: int) -> None:
        """Cut the power at ``cycle``: flash keeps its documented partial state, the MCU halts."""
        if cycle < self._core.now:
            raise ScheduleError(f"power cut at cycle {cycle} is in the past")

        def cut(t: int) -> None:
            self.flash.power_cut(t)
            self._core.halt(t, "power cut")

        self._core.schedule(cycle, cut)

    @property
    def halted(self) -> str | None:
        """Why the MCU stopped ("power cut", "IWDG reset"), or None while it runs."""
        return self._core.halted

    @property
    def halt_cycle(self) -> int:
        """The cycle the MCU halted at (-1 while it runs)."""
        return self._core.halt_cycle

    # ---------------------------------------------------------------- reporting
    @property
    def trace(self) -> list[TraceRecord]:
        """CPU/NVIC trace records (``McuConfig(trace=True)``), see :mod:`._trace`."""
        if self._core.trace is None:
            raise ValueError("tracing is off: build the Mcu with McuConfig(trace=True)")
        return self._core.trace

    def stats(self) -> McuStats:
        """The counters so far."""
        core = self._core
        busy = core.busy_cycles()  # folds in the fast path's deferred statistics first
        irqs: dict[str, IrqStats] = {}
        for irq in Irq:
            exc = irq + 16
            if core.st_count[exc] or core._handlers[exc] is not None:
                count = core.st_count[exc]
                irqs[irq_name(irq)] = IrqStats(
                    irq=int(irq),
                    name=irq_name(irq),
                    count=count,
                    latency_min=core.st_lat_min[exc] if count else 0,
                    latency_max=core.st_lat_max[exc] if count else 0,
                    latency_sum=core.st_lat_sum[exc],
                    body_cycles=core.st_body[exc],
                    overhead_cycles=core.st_overhead[exc],
                )
        batch = self.exti.batch_path
        return McuStats(
            cycles=core.now,
            busy_cycles=busy,
            irqs=irqs,
            lost_edges=tuple(self.exti.lost_edges),
            exti_requests=tuple(self.exti.requests),
            usart_overruns={u.name: u.overruns for u in (self.usart1, self.usart2)},
            usart_framing_errors={u.name: u.framing_errors for u in (self.usart1, self.usart2)},
            can_rx_overruns=self.can1.rx_overruns,
            timer_missed_updates={self.tim6.name: self.tim6.missed_updates},
            flash_errors=self.flash.errors,
            events=core.events,
            fast_path_edges=batch.edges if batch is not None else 0,
        )

    def __repr__(self) -> str:
        return f"Mcu(now={self.now}, halted={self.halted!r})"
