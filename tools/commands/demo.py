"""``opws demo``: the paper's line (0, 0, 0) -> (2000 mm, 2000 mm, 0), closed loop, end to end.

Starts the simulated board (``opws serve`` on a pty, in a subprocess, in real time), connects to
it with the host library like any robot program, waits for the gyro bias estimation, sets the
start pose (the paper's mechanical bracket), and drives the base along the line with the
paper's trajectory tracker, fed by the board's own poses, through the drive side channel; the
truth side channel gives the true pose. At the end it holds the end pose until its estimate has
arrived (within 2 mm for 0.2 s; at least 0.5 s, at most 5 s). It prints the final estimated
and true poses, the error, the board's CPU load and the link statistics, and writes
``trajectory.png``, ``truth.tum``, ``estimate.tum`` and ``report.md`` into ``--out``.
"""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING

from tools import arguments

if TYPE_CHECKING:
    from protocol.atomic import OutputFolder

_START = (0.0, 0.0)
_END = (2.0, 2.0)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    arguments.add_out_argument(
        parser, required=False, default="opws-demo", help_text="output folder (default opws-demo)"
    )
    parser.add_argument(
        "--speed-mps",
        type=arguments.real_in(0.05, 2.0, "m/s"),
        default=0.8,
        help="cruise speed, m/s (default 0.8; the paper drove 0.8 and 1.5)",
    )
    arguments.add_profile_argument(parser)
    arguments.add_seed_argument(parser)
    arguments.add_calibration_argument(parser)


def run(args: argparse.Namespace) -> int:
    from protocol.atomic import OutputError, OutputFolder

    try:
        # The files appear together once the run is complete (report.md last), or not at all.
        out = OutputFolder(args.out, "report.md")
    except OutputError as err:
        print(f"opws demo: error: {err}", file=sys.stderr)
        return 1
    try:
        return _run(args, out)
    except BaseException:
        out.abort()
        raise


def _run(args: argparse.Namespace, out: OutputFolder) -> int:
    from firmware_model.bench.server import ServeOptions
    from host import Device
    from host.control import Line, PathTracker
    from protocol import OpwsError
    from tools.commands.serve import command_line
    from tools.demo.board import Board, BoardError, LineClient
    from tools.demo.drive import run_line
    from tools.demo.report import outcome, summary_lines, write_plot, write_report, write_tum

    setup = (
        f"The paper's line (0, 0, 0) → (2000 mm, 2000 mm, 0) at {args.speed_mps} m/s, driven "
        f"closed loop on the board's own poses; profile `{args.profile}`, seed {args.seed}, "
        f"calibration `{args.calibration}`."
    )
    print(f"opws demo: {setup.replace('`', '')}", flush=True)
    serve_args = command_line(
        ServeOptions(
            scenario="idle",
            profile=args.profile,
            seed=args.seed,
            calibration=args.calibration,
            config={"bias_time_ms": 1000},
            port="pty",
            truth_rate_hz=1000.0,
        )
    )
    try:
        board = Board.start(serve_args)
    except BoardError as err:
        print(f"opws demo: error: {err}", file=sys.stderr)
        return 1
    clients: list[LineClient] = []
    try:
        print(f"  board: {board.host_url} (drive {board.drive_url}, truth {board.truth_url})")
        truth = LineClient(board.truth_url)
        clients.append(truth)
        drive = LineClient(board.drive_url)
        clients.append(drive)
        tracker = PathTracker([Line(_START, _END, 0.0)], speed_mps=args.speed_mps)
        with Device(board.host_url) as dev:
            result_run = run_line(dev, truth, drive, tracker, sys.stdout)
    except (OpwsError, OSError, BoardError) as err:
        print(f"\nopws demo: error: {err}", file=sys.stderr)
        out.abort()
        return 1
    finally:
        for client in clients:
            client.close()
        board.stop()
    result = outcome(result_run, path_m=2 * 2**0.5)
    write_tum(result_run, out)
    figure = write_plot(result_run, out, "trajectory.png", (_START, _END))
    write_report(result_run, result, out, setup, figure)
    out.commit()
    for line in summary_lines(result_run, result):
        print(line)
    files = ["trajectory.png"] if figure else []
    print(f"  wrote {', '.join([*files, 'truth.tum', 'estimate.tum', 'report.md'])} in {args.out}/")
    return 0
