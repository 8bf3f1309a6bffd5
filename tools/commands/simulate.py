"""``opws simulate``: world + MCU + firmware as fast as they run, no host; files and figures.

Writes into ``--out``: ``truth.tum``, ``estimate.tum``, ``stats.json`` and the capture of what
the board transmitted: ``capture.bin`` (serial link, for ``opws decode``) or ``capture.log``
(CAN link, candump -L text, for ``opws decode --can``). ``--json`` prints one JSON object (the
summary of ``stats.json``). Bad options are refused with one line (exit 2) before anything is
written. See docs/firmware.md, "opws simulate".
"""

from __future__ import annotations

import argparse
import json
import math
import sys


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--scenario", required=True, metavar="NAME|FILE", help="world scenario (opws scenarios)"
    )
    parser.add_argument(
        "--profile",
        default="paper",
        metavar="NAME|FILE",
        help="error profile: ideal, paper (default), harsh, or a file",
    )
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument(
        "--duration",
        type=float,
        metavar="S",
        help="simulated time in s (default: the scenario's, settle + motion + tail)",
    )
    parser.add_argument(
        "--decoder",
        default="exti",
        choices=("exti", "timer"),
        help="encoder decoding: EXTI edge interrupts (default) or the encoder-mode timers",
    )
    parser.add_argument(
        "--link", default="serial", choices=("serial", "can"), help="host link (default serial)"
    )
    parser.add_argument(
        "--calibration",
        default="true",
        choices=("identity", "true"),
        help="factory calibration: true (default: the board as calibrated for this robot) or "
        "identity (nominal geometry, k = 1, alpha = 0: the uncalibrated board)",
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="factory configuration override in the parameter's unit, e.g. integration=euler "
        "(repeatable)",
    )
    parser.add_argument(
        "--gyro-input", default="dma", choices=("dma", "rxne"), help="gyro UART path (firmware)"
    )
    parser.add_argument("--out", required=True, metavar="DIR", help="output directory")
    parser.add_argument("--json", action="store_true", help="print the summary as one JSON object")


def _parse_set(items: list[str]) -> dict[str, int | float | str]:
    out: dict[str, int | float | str] = {}
    for item in items:
        name, sep, text = item.partition("=")
        if not sep or not name.strip():
            raise ValueError(f"--set: expected NAME=VALUE, got {item!r}")
        value: int | float | str = text.strip()
        try:
            number = float(text)
        except ValueError:
            pass
        else:
            value = int(number) if number.is_integer() and "." not in text else number
        out[name.strip()] = value
    return out


def _validate(args: argparse.Namespace) -> dict[str, int | float | str]:
    from firmware_model.world import load_profile, load_scenario
    from protocol.catalogue import param

    if args.seed < 0:
        raise ValueError(f"--seed: expected a non-negative integer, got {args.seed}")
    if args.duration is not None and not (
        math.isfinite(args.duration) and 0.0 < args.duration <= 86400.0
    ):
        raise ValueError(f"--duration: expected 0..86400 s, got {args.duration:g}")
    overrides = _parse_set(args.set)
    for name, value in overrides.items():
        param(name).to_raw(value)
    load_scenario(args.scenario)
    load_profile(args.profile)
    return overrides


def run(args: argparse.Namespace) -> int:
    from firmware_model.rig import Rig, simulate
    from protocol.errors import OpwsError

    try:
        overrides = _validate(args)
        # Build the rig once up front so that every refusal happens before a file exists.
        Rig(
            args.scenario,
            args.profile,
            args.seed,
            link=args.link,
            decoder=args.decoder,
            calibration=args.calibration,
            config=overrides,
            gyro_input=args.gyro_input,
        )
    except (OpwsError, ValueError) as err:
        print(f"opws simulate: error: {err}", file=sys.stderr)
        return 2
    try:
        summary = simulate(
            args.scenario,
            args.profile,
            args.seed,
            duration_s=args.duration,
            decoder=args.decoder,
            link=args.link,
            calibration=args.calibration,
            out_dir=args.out,
            config=overrides,
            gyro_input=args.gyro_input,
        )
    except OSError as err:
        print(
            f"opws simulate: error: cannot write {args.out}: {err.strerror or err}", file=sys.stderr
        )
        return 2
    if args.json:
        print(json.dumps(summary))
        return 0
    capture = "capture.bin" if args.link == "serial" else "capture.log"
    print(
        f"{summary['scenario']} / {summary['profile']} / seed {summary['seed']} / "
        f"{summary['decoder']} / {summary['link']} / calibration {summary['calibration']}: "
        f"{summary['sim_seconds']:.3f} s simulated in {summary['wall_seconds']:.2f} s "
        f"({summary['realtime_factor']}x real time)"
    )
    final = summary["final_error_mm"]
    err_text = (
        "n/a" if final is None else f"{final:.3f} mm ({summary['final_error_pct_of_path']} %)"
    )
    print(
        f"  final error {err_text} over {summary['path_length_mm']:.1f} mm; poses sent "
        f"{summary['poses_sent']}, dropped {summary['poses_dropped']}, decoded "
        f"{summary['poses_decoded']}"
    )
    print(
        f"  CPU load {100 * summary['cpu_load']:.2f} %, lost edges {summary['lost_edges']}, "
        f"UART overruns {summary['uart_overruns']}, bad gyro frames {summary['gyro_frames_bad']}"
    )
    print(f"  wrote {args.out}/{{truth.tum, estimate.tum, {capture}, stats.json}}")
    return 0
