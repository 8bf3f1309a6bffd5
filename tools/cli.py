"""Entry point of the ``opws`` command line.

Subcommands live in :mod:`tools.commands`, one module each, and are imported only when chosen,
so ``opws --help`` never pays for numpy, python-can or the simulator. Their shared options
come from :mod:`tools.arguments`; a bad command line, refused by the parser or by the
command (:class:`tools.arguments.UsageError`), is one line on stderr and exit status 2.

Every command reports a failure as one line on stderr, ``opws COMMAND: error: WHAT``, never a
Python traceback (set ``OPWS_TRACEBACK=1`` to see one for a bug report), and exits with:

====  ========================================================================================
0     done; for ``record``, ``monitor`` and ``serve`` also a stop asked for by Ctrl-C, SIGTERM
      or ``--duration`` (their normal end: the recording is complete)
1     it failed while running: the device or link (no answer, NACK, port missing or busy), an
      output that cannot be written (read-only, disk full), an input that cannot be read or is
      damaged, a ``--check`` that found a difference, or a bug (``internal error``)
2     the command line is wrong, nothing was done: an unknown or malformed option or value, a
      malformed URL, an unknown scenario or profile, an input file or an output folder that
      does not exist
130   interrupted by SIGINT (Ctrl-C), 143 by SIGTERM (128 + the signal): an interrupted run
      writes no result (its outputs are written whole or not at all, see protocol.atomic)
====  ========================================================================================
"""

from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys
import threading
import traceback
from collections.abc import Iterator, Sequence
from contextlib import contextmanager

from protocol.errors import OpwsError
from tools.arguments import OpwsArgumentParser, UsageError

#: Subcommand name -> (module under ``tools.commands``, one-line help).
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("demo", "the paper's line driven closed loop on the simulated board, end to end"),
    "decode": ("decode", "decode a raw serial capture or a CAN log, one line per frame"),
    "info": ("info", "show a device's identity, versions and stream settings"),
    "monitor": ("monitor", "live view of a device: rate, pose, velocity, status, link statistics"),
    "record": ("record", "record a device's stream: CSV, TUM, raw, CAN log, MCAP, ROS 2 bag"),
    "bridge": ("bridge", "serve a device's stream live to Foxglove (WebSocket, loopback)"),
    "config": ("config", "get, set and save a device's configuration parameters by name"),
    "world": ("world", "run a scenario in the simulated world and write edges, gyro bytes, truth"),
    "scenarios": ("scenarios", "list the built-in world scenarios (--profiles: the profiles)"),
    "protocol-files": (
        "protocol_files",
        "regenerate the DBC, test vectors, JSON definition and PROTOCOL.md tables",
    ),
    "vectors": ("vectors", "write or re-check the fixed-point firmware's golden test vectors"),
    "cycles": ("cycles", "the C core's handler cycles on the Cortex-M4 against the model's costs"),
    "simulate": ("simulate", "world + MCU + firmware, no host: capture, truth, estimate, stats"),
    "serve": ("serve", "serve the simulated board on a pty, TCP or slcan port, in real time"),
    "bench": ("bench", "speed, latency, memory and start-up figures against their goals"),
    "calibrate": ("calibrate", "calibrate a board: the paper's recipe, or drive runs and fit"),
    "paper": ("paper", "the paper's experiments on the simulated robot, and opws's calibration"),
}


def _top_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="opws",
        description="opws: positioning subsystem simulator, host library and HIL bench.",
        epilog="Run 'opws COMMAND --help' for the options of one command.",
    )
    parser.add_argument("--version", action=_Version, help="show the version and the build")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (_module, help_text) in COMMANDS.items():
        sub.add_parser(name, help=help_text, add_help=False)
    return parser


class _Version(argparse.Action):
    """``--version``: the package's version and which build runs (found only when asked)."""

    def __init__(self, option_strings: list[str], dest: str, help: str | None = None) -> None:
        super().__init__(option_strings, dest, nargs=0, help=help)

    def __call__(self, parser: argparse.ArgumentParser, *_args: object, **_kw: object) -> None:
        from protocol._native import build_name

        print(f"opws {_version()} ({build_name()})")
        parser.exit()


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("opws")
    except PackageNotFoundError:
        return "unknown"


#: Exit statuses (see the module docstring).
EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised like Ctrl-C's KeyboardInterrupt so ``finally`` blocks and atomic
    outputs clean up (commands with their own stop handling install their own handler)."""

    signum = signal.SIGTERM


def interrupted_status(err: KeyboardInterrupt) -> int:
    """128 + the signal that interrupted: 130 for Ctrl-C, 143 for SIGTERM."""
    return 128 + int(getattr(err, "signum", signal.SIGINT))


@contextmanager
def _sigterm_raises() -> Iterator[None]:
    """While a command runs, SIGTERM raises :class:`Terminated` instead of killing at once."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: object) -> None:
        raise Terminated

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``opws`` with ``argv`` (default: ``sys.argv[1:]``) and return the exit status."""
    args_in = list(sys.argv[1:] if argv is None else argv)
    if not args_in or args_in[0] not in COMMANDS:
        parser = _top_parser()
        if not args_in:
            parser.print_help()
            return 2
        parser.parse_args(args_in)  # prints the error (or --help/--version) and exits
        return 2
    name, rest = args_in[0], args_in[1:]
    module = importlib.import_module(f"tools.commands.{COMMANDS[name][0]}")
    parser = OpwsArgumentParser(prog=f"opws {name}", description=COMMANDS[name][1])
    module.add_arguments(parser)
    try:
        args = parser.parse_args(rest)
        with _sigterm_raises():
            return int(module.run(args))
    except UsageError as err:
        # A bad command line, from argparse or from the command's own checks: one line.
        print(f"opws {name}: error: {err}", file=sys.stderr)
        return EXIT_USAGE
    except SystemExit as done:  # --help printed its text
        return done.code if isinstance(done.code, int) else 0
    except OpwsError as err:
        print(f"opws {name}: error: {_one_line(err)}", file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt as err:
        print(f"opws {name}: interrupted", file=sys.stderr)
        return interrupted_status(err)
    except BrokenPipeError:
        # The reader of our stdout went away (e.g. ``| head``): not an error of ours. Point
        # stdout at /dev/null so the interpreter's final flush does not fail again.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return EXIT_OK
    except Exception as err:  # a bug of ours: one line, and the traceback only when asked
        if os.environ.get("OPWS_TRACEBACK"):
            traceback.print_exc()
        print(
            f"opws {name}: internal error: {type(err).__name__}: {_one_line(err)} "
            "(OPWS_TRACEBACK=1 shows where; please report it)",
            file=sys.stderr,
        )
        return EXIT_FAILED


def _one_line(err: BaseException) -> str:
    return " ".join(str(err).split()) or type(err).__name__


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
