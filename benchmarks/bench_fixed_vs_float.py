"""Fixed-point odometry against the float64 reference over one hour at 1 kHz.

Prints, per integration method, the largest position and heading differences between the
fixed-point core and the float64 reference fed the same encoder counters and gyro float32
words (the must-hold: 0.01 mm and 1e-6 rad), then the speed of each implementation in Python
and their ratio.

    python benchmarks/bench_fixed_vs_float.py [--minutes 60] [--methods euler,midpoint,exact]
"""

from __future__ import annotations

import argparse
import sys
import time
from concurrent.futures import ProcessPoolExecutor

from firmware_model.firmware import (
    EXAMPLE_CALIBRATION,
    METHODS,
    FixedOdometry,
    Motion,
    OdometryConfig,
    ReferenceOdometry,
    compare,
    make_run,
)

#: A non-trivial calibration: scales, alpha, wheel offsets, centre, gyro scale and bias.
CALIBRATED = EXAMPLE_CALIBRATION
POSITION_LIMIT_M = 1e-5
HEADING_LIMIT_RAD = 1e-6


def _one(method: int, seconds: float) -> tuple[int, str, float]:
    start = time.perf_counter()
    run = make_run(1000 + method, seconds, motion=Motion(spin_radps=3.0))
    cfg = OdometryConfig.from_raw({**CALIBRATED, "integration": method})
    r = compare(cfg, run)
    ok = r.max_position_m < POSITION_LIMIT_M and r.max_heading_rad < HEADING_LIMIT_RAD
    line = (
        f"{METHODS[method]:>8}  steps {r.steps:>9,}  path {run.path_m / 1000:6.2f} km  "
        f"turns {run.heading_turns:7.0f}  max |dp| {r.max_position_m:.3e} m "
        f"({r.max_position_m / POSITION_LIMIT_M:.1e} of 0.01 mm)  max |dth| "
        f"{r.max_heading_rad:.3e} rad ({r.max_heading_rad / HEADING_LIMIT_RAD:.1e} of 1e-6)  "
        f"max |dv| {r.max_velocity_mps:.1e} m/s  {'OK' if ok else 'FAIL'}"
    )
    return int(ok), line, time.perf_counter() - start


def _speed(seconds: float) -> tuple[float, float]:
    run = make_run(7, seconds, motion=Motion(spin_radps=3.0))
    cfg = OdometryConfig.from_raw({**CALIBRATED, "integration": 2})
    rates = []
    for cls in (FixedOdometry, ReferenceOdometry):
        core = cls(cfg, run.counts0)
        start = time.perf_counter()
        for cx, cy, words in run.iter_steps():
            for w in words:
                core.add_gyro_word(w)
            core.step(cx, cy)
        rates.append(run.steps / (time.perf_counter() - start))
    return rates[0], rates[1]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=60.0, help="simulated minutes (60)")
    parser.add_argument("--methods", default="euler,midpoint,exact", help="integration methods")
    args = parser.parse_args(argv)
    try:
        methods = [METHODS.index(m) for m in args.methods.split(",")]
    except ValueError:
        print(f"unknown method in {args.methods!r}; valid: {', '.join(METHODS)}", file=sys.stderr)
        return 2
    seconds = args.minutes * 60.0
    print(f"fixed-point vs float64 reference, {args.minutes:g} min at 1 kHz, calibrated config")
    with ProcessPoolExecutor(max_workers=2) as pool:
        results = list(pool.map(_one, methods, [seconds] * len(methods)))
    for _, line, wall in results:
        print(f"{line}  ({wall:.0f} s wall)")
    fixed_rate, ref_rate = _speed(min(seconds, 60.0))
    print(
        f"speed (exact, centre, Python): fixed {fixed_rate:,.0f} steps/s, float reference "
        f"{ref_rate:,.0f} steps/s, fixed/float time ratio {ref_rate / fixed_rate:.2f}"
    )
    failed = sum(1 for ok, _, _ in results if not ok)
    print("all within the must-hold" if not failed else f"{failed} method(s) outside it")
    return 0


if __name__ == "__main__":
    sys.exit(main())
