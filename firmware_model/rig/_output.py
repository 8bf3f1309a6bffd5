"""What the rig hands out: host-side link output, ground truth, and run statistics."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from firmware_model.mcu import CanFrame, McuStats
from firmware_model.rig._tum import TumRows

I64 = npt.NDArray[np.int64]
F64 = npt.NDArray[np.float64]


@dataclass(frozen=True, init=False)
class Truth:
    """Ground truth samples (every 100 us physics step), field frame of the world.

    Attributes:
        cycle: rig cycle of each sample.
        x_c_m, y_c_m: robot centre O_C (m).
        x_r_m, y_r_m: odometer origin O_R (m).
        heading_rad: heading, CCW positive, unwrapped (rad).
        tum: the samples' ``truth.tum`` rows when the world's process formatted them
            (``Rig(world_process=True)``), else ``None``.
    """

    cycle: I64
    x_c_m: F64
    y_c_m: F64
    x_r_m: F64
    y_r_m: F64
    heading_rad: F64
    tum: TumRows | None = None

    # (written out: the compiled build makes this a direct store per field, where the
    # generated __init__ of a frozen dataclass is interpreted, ~1 us a call)
    def __init__(
        self,
        cycle: I64,
        x_c_m: F64,
        y_c_m: F64,
        x_r_m: F64,
        y_r_m: F64,
        heading_rad: F64,
        tum: TumRows | None = None,
    ) -> None:
        object.__setattr__(self, "cycle", cycle)
        object.__setattr__(self, "x_c_m", x_c_m)
        object.__setattr__(self, "y_c_m", y_c_m)
        object.__setattr__(self, "x_r_m", x_r_m)
        object.__setattr__(self, "y_r_m", y_r_m)
        object.__setattr__(self, "heading_rad", heading_rad)
        object.__setattr__(self, "tum", tum)

    @classmethod
    def empty(cls) -> Truth:
        z = np.zeros(0)
        return cls(np.zeros(0, np.int64), z, z, z, z, z)

    @classmethod
    def concatenate(cls, parts: list[Truth]) -> Truth:
        if not parts:
            return cls.empty()
        rows = [p.tum for p in parts if p.tum is not None]
        c, xc, yc, xr, yr, h = (
            np.concatenate([getattr(p, name) for p in parts]) for name in _TRUTH_FIELDS
        )
        tum = TumRows.concatenate(rows) if len(rows) == len(parts) else None
        return cls(c, xc, yc, xr, yr, h, tum)

    def select(self, a: int, b: int) -> Truth:
        """Samples ``a .. b-1`` (indices)."""
        return Truth(
            self.cycle[a:b],
            self.x_c_m[a:b],
            self.y_c_m[a:b],
            self.x_r_m[a:b],
            self.y_r_m[a:b],
            self.heading_rad[a:b],
            None if self.tum is None else self.tum.select(a, b),
        )

    def __len__(self) -> int:
        return int(self.cycle.size)


_TRUTH_FIELDS = ("cycle", "x_c_m", "y_c_m", "x_r_m", "y_r_m", "heading_rad")


@dataclass(frozen=True, init=False)
class RigOutput:
    """Everything the board sent to the host in ``[start_cycle, end_cycle)``, with the truth.

    Attributes:
        start_cycle, end_cycle: the span (rig cycles).
        serial_cycles: completion cycle (stop bit) of each byte of ``serial_data``.
        serial_data: the bytes USART2 transmitted.
        can_frames: ``(end-of-frame cycle, frame)`` of every CAN frame transmitted.
        truth: ground truth samples with cycles in the span.
    """

    start_cycle: int
    end_cycle: int
    serial_cycles: I64
    serial_data: bytes
    can_frames: list[tuple[int, CanFrame]]
    truth: Truth

    def __init__(  # (written out, as Truth's)
        self,
        start_cycle: int,
        end_cycle: int,
        serial_cycles: I64,
        serial_data: bytes,
        can_frames: list[tuple[int, CanFrame]],
        truth: Truth,
    ) -> None:
        object.__setattr__(self, "start_cycle", start_cycle)
        object.__setattr__(self, "end_cycle", end_cycle)
        object.__setattr__(self, "serial_cycles", serial_cycles)
        object.__setattr__(self, "serial_data", serial_data)
        object.__setattr__(self, "can_frames", can_frames)
        object.__setattr__(self, "truth", truth)


@dataclass(frozen=True)
class IrqSummary:
    """One interrupt over the whole run (every MCU power-up added together).

    Attributes:
        count: handler runs.
        latency_max: worst request-to-start latency, cycles.
        latency_mean: mean latency, cycles.
        body_cycles: cycles of the declared handler bodies.
        cycles: body plus entry/exit overhead, cycles.
    """

    count: int
    latency_max: int
    latency_mean: float
    body_cycles: int
    cycles: int


@dataclass(frozen=True)
class RigStats:
    """MCU statistics of the run so far, summed over every power-up.

    Attributes:
        powered_cycles: cycles the MCU was powered.
        busy_cycles: cycles the CPU was out of WFI sleep.
        cpu_load: busy / powered.
        irqs: per interrupt name.
        lost_edges: EXTI edges lost (pending bit still set), per line 0..3.
        exti_requests: EXTI edges that requested an interrupt, per line 0..3.
        usart_overruns: per USART name.
        usart_framing_errors: per USART name.
        can_rx_overruns: CAN receive FIFO overruns.
        timer_missed_updates: TIM6 updates that found UIF still set.
        flash_errors: refused flash operations.
        fast_path_edges: EXTI edges served by the MCU's batched fast path.
        events: events the MCU kernel processed.
        resets: ``(rig cycle, reason)`` of every halt (power cut, IWDG reset).
    """

    powered_cycles: int
    busy_cycles: int
    cpu_load: float
    irqs: dict[str, IrqSummary]
    lost_edges: tuple[int, ...]
    exti_requests: tuple[int, ...]
    usart_overruns: dict[str, int]
    usart_framing_errors: dict[str, int]
    can_rx_overruns: int
    timer_missed_updates: int
    flash_errors: int
    fast_path_edges: int
    events: int
    resets: list[tuple[int, str]] = field(default_factory=list)


def merge_stats(parts: list[McuStats], resets: list[tuple[int, str]]) -> RigStats:
    """Add the statistics of several MCU power-ups together."""
    irqs: dict[str, list[int]] = {}
    for st in parts:
        for name, s in st.irqs.items():
            acc = irqs.setdefault(name, [0, 0, 0, 0, 0])
            acc[0] += s.count
            acc[1] = max(acc[1], s.latency_max if s.count else 0)
            acc[2] += s.latency_sum
            acc[3] += s.body_cycles
            acc[4] += s.cycles
    summaries = {
        name: IrqSummary(a[0], a[1], a[2] / a[0] if a[0] else 0.0, a[3], a[4])
        for name, a in irqs.items()
    }
    powered = sum(st.cycles for st in parts)
    busy = sum(st.busy_cycles for st in parts)

    def per_line(attr: str) -> tuple[int, ...]:
        return tuple(sum(getattr(st, attr)[line] for st in parts) for line in range(4))

    def per_name(attr: str) -> dict[str, int]:
        out: dict[str, int] = {}
        for st in parts:
            for k, v in getattr(st, attr).items():
                out[k] = out.get(k, 0) + v
        return out

    return RigStats(
        powered_cycles=powered,
        busy_cycles=busy,
        cpu_load=busy / powered if powered else 0.0,
        irqs=summaries,
        lost_edges=per_line("lost_edges"),
        exti_requests=per_line("exti_requests"),
        usart_overruns=per_name("usart_overruns"),
        usart_framing_errors=per_name("usart_framing_errors"),
        can_rx_overruns=sum(st.can_rx_overruns for st in parts),
        timer_missed_updates=sum(sum(st.timer_missed_updates.values()) for st in parts),
        flash_errors=sum(st.flash_errors for st in parts),
        fast_path_edges=sum(st.fast_path_edges for st in parts),
        events=sum(st.events for st in parts),
        resets=list(resets),
    )
