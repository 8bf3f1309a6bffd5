"""MCU model speed: one simulated second at 150 000 encoder edges/s.

Scenario (the rig's full-rate case): two quadrature axes, 75 000 edges/s each with jitter, a
1 kHz TIM6 tick, and 1 kHz gyro frames of 36 bytes at 921 600 baud on USART1. Inputs are fed
window by window (1 ms and 10 ms windows) as the rig does. Configurations:

- ``exti``: every edge an EXTI interrupt (handler cost 40 cycles), USART1 RX by DMA into a
  circular buffer with the idle-line interrupt; fast path on (the decoder's batch form with
  the prefix extension: evaluated once per plan), then the plain batch form (run once per
  pass), then the scalar kernel alone;
- ``exti+rxne``: the same with an RXNE interrupt per gyro byte;
- ``timer``: the encoders counted by TIM2/TIM3 in encoder mode (no edge interrupt).

Prints wall time (best of three runs), events per second and the real-time factor (simulated
time / wall time).
Run: ``python benchmarks/bench_mcu.py``.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from firmware_model.mcu import (
    CR1_IDLEIE,
    CR1_RE,
    CR1_RXNEIE,
    CR1_UE,
    CR3_DMAR,
    CostTable,
    Irq,
    Mcu,
    McuConfig,
)

HZ = 168_000_000
REPEATS = 3
EDGES_PER_S = 150_000
SECONDS = 1

COSTS = CostTable(
    "bench",
    edge=(40, "trivial EXTI handler: IDR read, table lookup, count update, PR clear"),
    tick=(600, "stand-in odometry step"),
    byte=(30, "RXNE handler: DR read into a ring buffer"),
    idle=(200, "idle-line handler: note the DMA position of the frame"),
)
_QUAD = np.zeros(16, np.int64)
for _p, _n in ((0, 1), (1, 3), (3, 2), (2, 0)):
    _QUAD[_p * 4 + _n] = 1
    _QUAD[_n * 4 + _p] = -1


def make_inputs(seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Edges of two axes moving forward at 75 000 edges/s each, +-30 % jitter per edge."""
    rng = np.random.Generator(np.random.PCG64(seed))
    per_axis = EDGES_PER_S * SECONDS // 2
    period = HZ // (EDGES_PER_S // 2)
    parts = []
    for axis in (0, 1):
        t = 1000 + axis * 517 + np.arange(per_axis, dtype=np.int64) * period
        t += rng.integers(-period * 3 // 10, period * 3 // 10 + 1, per_axis)
        t.sort()
        k = np.arange(per_axis)
        line = 2 * axis + (k % 2)  # A, B, A, B: quadrature forward
        level = ((k // 2) % 2 == 0).astype(np.uint8)
        level = np.where(k % 2 == 0, level, level)
        parts.append((t, line.astype(np.uint8), level))
    cyc = np.concatenate([p[0] for p in parts])
    line = np.concatenate([p[1] for p in parts])
    lvl = np.concatenate([p[2] for p in parts])
    order = np.argsort(cyc, kind="stable")
    return cyc[order], line[order], lvl[order]


def gyro_bytes(usart_char: int) -> tuple[np.ndarray, np.ndarray]:
    """1 kHz frames of 36 bytes, back to back at the USART's character time."""
    frames = 1000 * SECONDS
    starts = 5000 + np.arange(frames, dtype=np.int64) * (HZ // 1000)
    cyc = (starts[:, None] + usart_char * np.arange(1, 37)[None, :]).ravel()
    vals = np.tile(np.arange(36, dtype=np.uint8), frames)
    return cyc, vals


class PlainBatch:
    """The decoder's plain batch form only (no prefix extension): run once per pass."""

    def __init__(self, fw: Firmware) -> None:
        self.fw = fw

    def run_batch(self, irqs: np.ndarray, idr: np.ndarray, starts: np.ndarray) -> np.ndarray:
        return self.fw.run_batch(irqs, idr, starts)

    def save(self) -> Any:
        return self.fw.save()

    def restore(self, snap: Any) -> None:
        self.fw.restore(snap)


class Firmware:
    def __init__(self, mcu: Mcu, mode: str) -> None:
        self.mcu = mcu
        self.state = [0, 0]
        self.count = [0, 0]
        self._spec: list[tuple[Any, ...]] = []
        self._pending: int | None = None
        self._at = 0
        self.rx = bytearray(72)
        mcu.tim6.configure(psc=83, arr=999)
        mcu.tim6.dier = 1
        mcu.nvic.set_handler(Irq.TIM6_DAC, self.on_tick, 2)
        mcu.tim6.start()
        mcu.usart1.set_baud(921_600)
        if mode == "timer":
            mcu.tim2.configure_encoder(sms=3, ic1f=3, ic2f=3, arr=0xFFFF)
            mcu.tim3.configure_encoder(sms=3, ic1f=3, ic2f=3)
            mcu.tim2.enable()
            mcu.tim3.enable()
        else:
            mcu.exti.configure(0b1111)
            batch: Any = PlainBatch(self) if mode == "exti-plain" else self
            for line in range(4):
                mcu.nvic.set_handler(Irq.EXTI0 + line, self.edge(line), 1, batch=batch)
        if mode == "exti+rxne":
            mcu.usart1.cr1 = CR1_UE | CR1_RE | CR1_RXNEIE
            mcu.nvic.set_handler(Irq.USART1, self.on_byte, 3)
        else:
            mcu.usart1.cr3 = CR3_DMAR
            mcu.usart1.rx_dma.start_rx(self.rx, circular=True)
            mcu.usart1.cr1 = CR1_UE | CR1_RE | CR1_IDLEIE
            mcu.nvic.set_handler(Irq.USART1, self.on_idle, 3)

    def edge(self, line: int) -> Callable[[], int]:
        mcu, axis = self.mcu, line // 2

        def on_edge() -> int:
            self._materialise()
            mcu.exti.pr = 1 << line
            new = (mcu.gpio.idr >> (2 * axis)) & 3
            self.count[axis] += int(_QUAD[self.state[axis] * 4 + new])
            self.state[axis] = new
            return COSTS.edge

        return on_edge

    def save(self) -> tuple[list[int], list[int]]:
        self._materialise()
        return (list(self.state), list(self.count))

    def restore(self, snap: tuple[list[int], list[int]]) -> None:
        self.state, self.count = list(snap[0]), list(snap[1])

    # Prefix extension (ExtiBatchPrefix): evaluate a plan once, then apply it prefix by prefix.
    def speculate(self, irqs: np.ndarray, idr: np.ndarray, starts: np.ndarray) -> np.ndarray:
        self._materialise()
        axis = (irqs - Irq.EXTI0) // 2
        self._spec = []
        for ax in (0, 1):
            idx = np.flatnonzero(axis == ax)
            new = (idr[idx] >> (2 * ax)) & 3
            prev = np.concatenate(([self.state[ax]], new))
            move = np.concatenate(([0], np.cumsum(_QUAD[prev[:-1] * 4 + new])))
            self._spec.append((idx, prev, move, self.count[ax]))
        self._at = 0
        return np.full(irqs.size, int(COSTS.edge), np.int64)

    def advance(self, runs: int) -> None:
        self._pending = runs  # applied when the state is next read (cheap between handlers)

    def _materialise(self) -> None:
        runs, self._pending = self._pending, None
        if runs is not None:
            for ax, (idx, prev, move, c0) in enumerate(self._spec):
                j = int(idx.searchsorted(runs))
                self.state[ax] = int(prev[j])
                self.count[ax] = c0 + int(move[j])
            self._at = runs

    def intact(self, runs: int) -> bool:
        if self._pending is not None and self._pending == runs:
            return True
        self._materialise()
        want = []
        for idx, prev, move, c0 in self._spec:
            j = int(idx.searchsorted(runs))
            want += [int(prev[j]), c0 + int(move[j])]
        return want == [self.state[0], self.count[0], self.state[1], self.count[1]]

    def counts(self) -> tuple[int, int]:
        self._materialise()
        return self.count[0], self.count[1]

    def run_batch(self, irqs: np.ndarray, idr: np.ndarray, starts: np.ndarray) -> np.ndarray:
        self._materialise()
        axis = (irqs - Irq.EXTI0) // 2
        for ax in (0, 1):
            new = (idr[axis == ax] >> (2 * ax)) & 3
            if new.size:
                prev = np.concatenate(([self.state[ax]], new[:-1]))
                self.count[ax] += int(_QUAD[prev * 4 + new].sum())
                self.state[ax] = int(new[-1])
        return np.full(irqs.size, int(COSTS.edge), np.int64)

    def on_tick(self) -> int:
        self.mcu.tim6.sr = 0
        if self.mcu.tim2.enabled:
            _ = self.mcu.tim2.cnt, self.mcu.tim3.cnt
        return COSTS.tick

    def on_byte(self) -> int:
        self.mcu.usart1.sr  # noqa: B018 - the SR-then-DR read sequence
        self.mcu.usart1.dr  # noqa: B018
        return COSTS.byte

    def on_idle(self) -> int:
        u = self.mcu.usart1
        u.sr  # noqa: B018
        u.dr  # noqa: B018
        _ = u.rx_dma.ndtr
        return COSTS.idle


def run(mode: str, window_ms: int, fast: bool, inputs: tuple) -> dict[str, Any]:
    cyc, line, lvl = inputs
    mcu = Mcu(McuConfig(fast=fast))
    fw = Firmware(mcu, mode)
    bcyc, bval = gyro_bytes(mcu.usart1.char_cycles)
    window = HZ // 1000 * window_ms
    end = HZ * SECONDS
    t0 = time.perf_counter()
    t = 0
    while t < end:
        nxt = min(end, t + window)
        a, b = np.searchsorted(cyc, [t, nxt])
        mcu.gpio.schedule_edges(cyc[a:b], line[a:b], lvl[a:b])
        # Bytes are fed one character ahead (their start bit must be known).
        c, d = np.searchsorted(bcyc, [t + mcu.usart1.char_cycles, nxt + mcu.usart1.char_cycles])
        if t == 0:
            c = 0
        mcu.usart1.schedule_rx(bcyc[c:d], bval[c:d])
        mcu.run_until(nxt)
        t = nxt
    wall = time.perf_counter() - t0
    st = mcu.stats()
    counts = (mcu.tim2.counts, mcu.tim3.counts) if mode == "timer" else fw.counts()
    return {
        "wall_s": wall,
        "events": st.events,
        "events_per_s": st.events / wall,
        "rt_factor": SECONDS / wall,
        "cpu_load": st.cpu_load,
        "lost": sum(st.lost_edges),
        "fast_edges": st.fast_path_edges,
        "counts": counts,
    }


def _wall(r: dict[str, Any]) -> float:
    return float(r["wall_s"])


def main() -> int:
    inputs = make_inputs(1)
    print(f"one simulated second, {EDGES_PER_S} edges/s, 1 kHz TIM6, 1 kHz 36-byte frames")
    print(
        f"{'mode':<12}{'window':>6}{'path':>8}{'wall s':>9}{'events':>9}{'events/s':>11}"
        f"{'x real time':>12}{'CPU load':>10}{'lost':>6}  counts"
    )
    results = {}
    for mode, window, fast in (
        ("exti", 1, True),
        ("exti", 10, True),
        ("exti-plain", 10, True),
        ("exti", 10, False),
        ("exti+rxne", 10, True),
        ("timer", 1, True),
        ("timer", 10, True),
    ):
        # Best of three: the machine is shared, the minimum is the model's own cost.
        r = min((run(mode, window, fast, inputs) for _ in range(REPEATS)), key=_wall)
        results[(mode, window, fast)] = r
        print(
            f"{mode:<12}{window:>4}ms{'fast' if fast else 'scalar':>8}{r['wall_s']:>9.3f}"
            f"{r['events']:>9}{r['events_per_s']:>11.0f}{r['rt_factor']:>12.1f}"
            f"{100 * r['cpu_load']:>9.2f}%{r['lost']:>6}  {r['counts']}"
        )
    f, s = results[("exti", 10, True)], results[("exti", 10, False)]
    print(
        f"fast path / scalar kernel speed-up (exti, 10 ms windows): "
        f"{s['wall_s'] / f['wall_s']:.1f}x; identical counts: {f['counts'] == s['counts']}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
