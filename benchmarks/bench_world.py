"""World model figures: speed of ``opws world``, encoder edge rate of ``full-rate``, and the
paper profile's figures (one 5000 mm run, Table 1 spread, gyro integral error, ARW).

Run: ``python benchmarks/bench_world.py`` (prints figures, exits 0).
"""

from __future__ import annotations

import math
import struct
import tempfile
import time

import numpy as np

from firmware_model.world import World
from firmware_model.world._files import write_run

CLOCK = 168_000_000
MS = CLOCK // 1000


def decode(line: np.ndarray, level: np.ndarray, wheel: int) -> int:
    """Net quadrature count of one wheel (independent of the generator)."""
    m = (line // 2) == wheel
    ln, lv = line[m] % 2, level[m].astype(int)
    idx = np.arange(ln.size)
    ab = []
    for which in (0, 1):
        last = np.maximum.accumulate(np.where(ln == which, idx, -1))
        ab.append(np.where(last >= 0, lv[np.maximum(last, 0)], 0))
    state = np.array([[0, 3], [1, 2]])[ab[0], ab[1]]
    d = np.diff(np.concatenate(([0], state))) % 4
    return int(np.sum(d == 1) - np.sum(d == 3))


def gz(chunk) -> np.ndarray:
    data = chunk.gyro_bytes()
    return np.array(
        [struct.unpack(">f", data[i + 12 : i + 16])[0] for i in range(0, len(data), 36)]
    )


def bench_cli_line() -> None:
    world = World("paper-line-1.5", "paper", seed=0)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        facts = write_run(world, tmp, 60.0)
        wall = time.perf_counter() - t0
    t0 = time.perf_counter()
    World("paper-line-1.5", "paper", seed=0).run(60.0)
    sim = time.perf_counter() - t0
    print(
        f"opws world paper-line-1.5 --duration 60 (paper): {wall:.2f} s wall with files "
        f"({60 / wall:.1f}x real time); world alone {sim:.2f} s ({60 / sim:.1f}x); "
        f"files/world = {wall / sim:.2f}"
    )
    print(f"  {facts['totals']['edges']} edges, {facts['totals']['gyro_bytes']} gyro bytes")


def bench_full_rate() -> None:
    w = World("full-rate", "paper", seed=0)
    t0 = time.perf_counter()
    c = w.run()
    big = time.perf_counter() - t0
    sec = c.edge_cycle // CLOCK
    per_s = np.bincount(sec)
    moving = (c.truth_cycle[-1] / CLOCK, w.scenario.settle_s, w.scenario.motion_end_s)
    in_motion = (c.edge_cycle >= moving[1] * CLOCK) & (c.edge_cycle < moving[2] * CLOCK)
    mean_rate = in_motion.sum() / (moving[2] - moving[1])
    win = c.edge_cycle[in_motion]
    # Peak over 10 ms windows
    peak = np.bincount((win // (10 * MS)).astype(np.int64)).max() * 100
    print(
        f"full-rate (8192 counts/rev, 1.5 m/s): {c.edge_cycle.size} edges; "
        f"mean {mean_rate:,.0f} edges/s while moving, peak {peak:,.0f} edges/s (10 ms), "
        f"busiest 1 s {per_s.max():,} edges"
    )
    w2 = World("full-rate", "paper", seed=0)
    t0 = time.perf_counter()
    while w2.cycle < w2.end_cycle:
        w2.advance(min(w2.end_cycle, w2.cycle + MS))
    small = time.perf_counter() - t0
    dur = w.scenario.duration_s
    print(
        f"  world in 1 s windows: {big:.2f} s wall for {dur:.1f} s ({dur / big:.1f}x real time);"
        f" in 1 ms windows: {small:.2f} s ({dur / small:.1f}x); 1 ms / 1 s = {small / big:.1f}"
    )


def paper_5000() -> None:
    for scen, wheel in (("straight-x", 0), ("straight-y", 1)):
        w = World(scen, "paper", seed=0)
        c = w.run()
        nx, ny = decode(c.edge_line, c.edge_level, 0), decode(c.edge_line, c.edge_level, 1)
        per = math.pi * 0.038 / 4096 * 1000
        print(
            f"{scen} 5000 mm, 0.8 m/s, paper, seed 0: true travel X {c.end.travel_x_m * 1e3:.3f}"
            f" mm, Y {c.end.travel_y_m * 1e3:.3f} mm; counts X {nx}, Y {ny} "
            f"(odometer {nx * per:.2f} / {ny * per:.2f} mm; "
            f"ideal {5000 / per:.1f} counts for 5000 mm)"
        )
        _ = wheel


def table1() -> None:
    per = math.pi * 0.038 / 4096
    for speed in (0.4, 0.8, 1.2):
        for scen, wheel in (("straight-x", 0), ("straight-y", 1)):
            l2 = []
            for seed in range(20):
                c = World(scen, "paper", seed=100 + seed, speed_mps=speed).run()
                odo = decode(c.edge_line, c.edge_level, wheel) * per * 1000
                l2.append(5000 * 5000 / odo)
            a = np.array(l2)
            print(
                f"Table 1 equivalent {scen} {speed} m/s, 20 seeds: avg {a.mean():.1f} mm, "
                f"sample std {a.std(ddof=1):.2f} mm (paper X 5032.7 / 2.6, Y 5036.2 / 2.0)"
            )


def gyro_figures() -> None:
    worst = 0.0
    for seed in range(5):
        c = World("spin", "paper", seed=seed).run()
        g = gz(c).astype(np.float64)
        t = c.frame_sample_cycle / CLOCK
        heading = np.cumsum(g - g[t <= 2.0].mean())
        truth = np.cumsum(c.frame_true_dtheta_rad)
        worst = max(worst, float(np.degrees(np.abs(heading - truth)).max()))
    print(
        f"gyro integral error over the Fig. 8 spins (paper, 5 seeds): max {worst:.3f} deg "
        "(paper: within 1 deg)"
    )
    c = World("idle", "paper", seed=21).run(duration_s=300.0)
    rate = gz(c).astype(np.float64) * 1000.0
    for m in (100, 1000):
        n = rate.size // m
        means = rate[: n * m].reshape(n, m).mean(axis=1)
        adev = math.sqrt(0.5 * np.mean(np.diff(means) ** 2))
        arw = adev * math.sqrt(m / 1000) * 180 / math.pi * 60
        print(
            f"ARW from a 300 s still run, Allan at tau = {m / 1000:g} s: {arw:.5f} deg/sqrt(h)"
            " (configured 0.012)"
        )


def main() -> int:
    bench_cli_line()
    bench_full_rate()
    paper_5000()
    table1()
    gyro_figures()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
