"""``opws serve``: the simulated board on a pty, a TCP port or an slcan adapter, in real time.

Prints three lines, ``host: URL``, ``drive: URL`` and ``truth: URL``, then serves until SIGINT
or SIGTERM (or ``--duration``). The host URL is what ``opws info``/``monitor``/``record`` and
``host.Device`` take; drive and truth are the simulation-only side channels of PROTOCOL.md §12.
"""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path


def _name_value(text: str) -> tuple[str, str]:
    name, sep, value = text.partition("=")
    if not sep or not name:
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {text!r}")
    return name.strip(), value.strip()


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--link", choices=("serial", "can"), default="serial")
    parser.add_argument(
        "--port",
        default=None,
        help="pty | tcp:PORT (serial link); slcan | virtual:CHANNEL (CAN link). "
        "Default: pty for serial, slcan for CAN",
    )
    parser.add_argument("--scenario", default="idle", help="world scenario (default idle: driven)")
    parser.add_argument("--profile", default="paper", help="error profile (default paper)")
    parser.add_argument("--seed", type=int, default=0)
    pace = parser.add_mutually_exclusive_group()
    pace.add_argument("--speed", type=float, default=1.0, help="simulated s per wall s")
    pace.add_argument("--free-run", action="store_true", help="as fast as possible, back-pressure")
    parser.add_argument(
        "--faults", default="", help="link faults, e.g. ber=1e-5,drop=1e-4,unplug=3+1"
    )
    parser.add_argument("--calibration", choices=("identity", "true"), default="true")
    parser.add_argument(
        "--decoder",
        choices=("exti", "timer"),
        default="exti",
        help="encoder decoding: EXTI edge interrupts (default, as opws simulate) or timers",
    )
    parser.add_argument(
        "--set",
        type=_name_value,
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="factory configuration override in the parameter's unit (repeatable), "
        "e.g. bias_time_ms=500",
    )
    parser.add_argument("--duration", type=float, default=None, help="stop after S simulated s")
    parser.add_argument("--capture", type=Path, default=None, help="write what the board sent")
    parser.add_argument("--truth-rate", type=float, default=100.0, help="truth lines per sim s")


def run(args: argparse.Namespace) -> int:
    from firmware_model.bench.faults import FaultSpec
    from firmware_model.bench.server import BenchServer, ServeOptions

    port = args.port or ("pty" if args.link == "serial" else "slcan")
    if args.truth_rate <= 0 or (args.duration is not None and args.duration <= 0):
        print("opws serve: error: --truth-rate and --duration expect values > 0", file=sys.stderr)
        return 2
    try:
        options = ServeOptions(
            link=args.link,
            port=port,
            scenario=args.scenario,
            profile=args.profile,
            seed=args.seed,
            speed=args.speed,
            free_run=args.free_run,
            faults=FaultSpec.parse(args.faults),
            calibration=args.calibration,
            decoder=args.decoder,
            config=dict(args.set),
            truth_rate_hz=args.truth_rate,
            duration_s=args.duration,
            capture=args.capture,
        )
        server = BenchServer(options)
    except (ValueError, OSError) as err:
        print(f"opws serve: error: {err}", file=sys.stderr)
        return 2
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda _signum, _frame: server.stop())
    try:
        for name, url in server.urls.items():
            print(f"{name}: {url}", flush=True)
        report = server.run()
    finally:
        server.close()
    print(
        f"opws serve: stopped after {report.sim_s:.3f} s simulated in {report.wall_s:.3f} s; "
        f"pacing fell behind {report.behind} times (worst {1000 * report.worst_lag_s:.1f} ms); "
        f"sent {report.bytes_out} bytes, {report.frames_out} CAN frames",
        file=sys.stderr,
    )
    return 0
