"""Statistics of one run: per-interrupt latency and cycles, CPU load, lost events."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class IrqStats:
    """What one interrupt cost and how late it ran.

    Attributes:
        irq: CMSIS IRQ number.
        name: its name.
        count: handler runs.
        latency_min, latency_max: request (pending bit set) to handler start, in cycles.
        latency_sum: sum of the latencies, in cycles.
        body_cycles: sum of the declared costs of the paths taken.
        overhead_cycles: entry, tail-chain and exit cycles attributed to this interrupt.
    """

    irq: int
    name: str
    count: int
    latency_min: int
    latency_max: int
    latency_sum: int
    body_cycles: int
    overhead_cycles: int

    @property
    def latency_mean(self) -> float:
        """Mean latency in cycles (0.0 before the first run)."""
        return self.latency_sum / self.count if self.count else 0.0

    @property
    def cycles(self) -> int:
        """Body plus overhead cycles."""
        return self.body_cycles + self.overhead_cycles


@dataclass(frozen=True)
class McuStats:
    """A snapshot of the MCU's counters.

    Attributes:
        cycles: simulated cycles so far.
        busy_cycles: cycles the CPU was not asleep in WFI.
        irqs: per interrupt name, for every interrupt that ran or has a handler.
        lost_edges: per EXTI line, edges that arrived while the pending bit was set.
        exti_requests: per EXTI line, edges that set the pending bit.
        usart_overruns, usart_framing_errors: per USART name.
        can_rx_overruns: frames lost to a full receive FIFO 0.
        timer_missed_updates: per basic timer, updates that found UIF still set.
        flash_errors: refused flash operations (WRPERR, PGAERR, PGSERR).
        events: events processed (edges and peripheral events).
        fast_path_edges: EXTI edges served by the batched fast path.
    """

    cycles: int
    busy_cycles: int
    irqs: dict[str, IrqStats]
    lost_edges: tuple[int, ...]
    exti_requests: tuple[int, ...]
    usart_overruns: dict[str, int] = field(default_factory=dict)
    usart_framing_errors: dict[str, int] = field(default_factory=dict)
    can_rx_overruns: int = 0
    timer_missed_updates: dict[str, int] = field(default_factory=dict)
    flash_errors: int = 0
    events: int = 0
    fast_path_edges: int = 0

    @property
    def cpu_load(self) -> float:
        """Busy cycles / total cycles (0.0 at cycle 0)."""
        return self.busy_cycles / self.cycles if self.cycles else 0.0

    def summary(self) -> str:
        """A plain-text table of the interrupts and the loss counters."""
        lines = [
            f"cycles {self.cycles}  busy {self.busy_cycles}  CPU load {100 * self.cpu_load:.2f} %",
            f"{'interrupt':<14}{'count':>10}{'lat min':>9}{'lat mean':>10}{'lat max':>9}"
            f"{'cycles':>14}",
        ]
        for st in self.irqs.values():
            if not st.count:
                continue
            lines.append(
                f"{st.name:<14}{st.count:>10}{st.latency_min:>9}{st.latency_mean:>10.1f}"
                f"{st.latency_max:>9}{st.cycles:>14}"
            )
        lines.append(
            f"lost EXTI edges {sum(self.lost_edges)}  USART overruns "
            f"{sum(self.usart_overruns.values())}  CAN RX overruns {self.can_rx_overruns}"
        )
        return "\n".join(lines)
