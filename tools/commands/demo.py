"""``opws demo``: the paper's line (0, 0, 0) -> (2000 mm, 2000 mm, 0), closed loop, end to end.

Starts the simulated board (``opws serve`` on a pty, in a subprocess, in real time), connects to
it with the host library like any robot program, waits for the gyro bias estimation, sets the
start pose (the paper's mechanical bracket), and drives the base along the line with the
paper's trajectory tracker, fed by the board's own poses, through the drive side channel; the
truth side channel gives the true pose. It prints the final estimated and true poses, the
error, the board's CPU load and the link statistics, and writes ``trajectory.png``,
``truth.tum``, ``estimate.tum`` and ``report.md`` into ``--out``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

_START = (0.0, 0.0)
_END = (2.0, 2.0)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=Path, default=Path("opws-demo"), help="output folder")
    parser.add_argument(
        "--speed-mps", type=float, default=0.8, help="cruise speed (paper: 0.8, 1.5)"
    )
    parser.add_argument("--profile", default="paper", help="error profile of the simulated robot")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--calibration",
        choices=("true", "identity"),
        default="true",
        help="board calibrated (true) or left at the nominal factory values (identity)",
    )


def run(args: argparse.Namespace) -> int:
    from host import Device
    from host.control import Line, PathTracker
    from protocol import OpwsError
    from tools.demo.board import Board, BoardError, LineClient
    from tools.demo.drive import run_line
    from tools.demo.report import outcome, summary_lines, write_plot, write_report, write_tum

    if not 0.05 <= args.speed_mps <= 2.0:
        print("opws demo: error: --speed-mps expected 0.05..2.0", file=sys.stderr)
        return 2
    try:
        args.out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        print(f"opws demo: error: cannot create {args.out}: {err.strerror}", file=sys.stderr)
        return 2
    setup = (
        f"The paper's line (0, 0, 0) → (2000 mm, 2000 mm, 0) at {args.speed_mps} m/s, driven "
        f"closed loop on the board's own poses; profile `{args.profile}`, seed {args.seed}, "
        f"calibration `{args.calibration}`."
    )
    print(f"opws demo: {setup.replace('`', '')}", flush=True)
    serve_args = [
        "--port", "pty", "--scenario", "idle", "--profile", args.profile, "--seed", str(args.seed),
        "--calibration", args.calibration, "--truth-rate", "1000", "--set", "bias_time_ms=1000",
    ]  # fmt: skip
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
        return 1
    finally:
        for client in clients:
            client.close()
        board.stop()
    result = outcome(result_run, path_m=2 * 2**0.5)
    write_tum(result_run, args.out)
    figure = write_plot(result_run, args.out / "trajectory.png", (_START, _END))
    write_report(result_run, result, args.out, setup, figure)
    for line in summary_lines(result_run, result):
        print(line)
    files = ["trajectory.png"] if figure else []
    print(f"  wrote {', '.join([*files, 'truth.tum', 'estimate.tum', 'report.md'])} in {args.out}/")
    return 0
