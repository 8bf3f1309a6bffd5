"""The world computed in a second process, ahead of the rig, for runs nothing closes the loop of.

In ``opws simulate`` nothing the board does changes the world (host requests go to the board,
not to the robot), so the world can run ahead on the machine's other core: a child process
advances its own :class:`~firmware_model.world.World` (the same arguments, so the same run bit
for bit: any split into windows gives the same arrays) block by block and sends each block's
edges, gyro bytes and truth through a pipe, a few blocks ahead, as one message of raw arrays
(the rig's arrays are views of it: no pickling); the rig slices them window by window as it
would slice its own world's hand-out. The child also formats the truth's ``truth.tum`` rows
(:class:`BoardFrame`), which the rig's process, the critical path, then only writes. The
world's own object stays in the rig process for everything that is not its run (hardware,
profile, calibration, end of the run).

A world that must react (a command, a release, a gyro fault, a measurement) cannot be computed
ahead this way: those calls raise :class:`RigError`.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import traceback
from multiprocessing.connection import Connection
from typing import Any

import numpy as np
import numpy.typing as npt

from firmware_model.rig._board_frame import BoardFrame
from firmware_model.rig._errors import RigError
from firmware_model.rig._output import Truth
from firmware_model.rig._tum import TumRows
from firmware_model.world import Handout, World

try:
    import fcntl
except ImportError:  # not on Windows: the pipe keeps the system's buffer
    fcntl = None  # type: ignore[assignment]

I64 = npt.NDArray[np.int64]
U8 = npt.NDArray[np.uint8]
F64 = npt.NDArray[np.float64]

#: Simulated time per block the child computes (s); blocks the rig takes ahead of its need
#: when they are ready (the rest wait in the pipe, which bounds how far the child runs ahead).
BLOCK_S = 0.05
BLOCKS_AHEAD = 4
#: The pipe's buffer asked for (bytes; Linux allows up to ``/proc/sys/fs/pipe-max-size``,
#: 1 MiB by default): several whole blocks, so that the child runs ahead of the rig by more
#: than the time the machine may keep it off a core, and the rig reads a block at once
#: instead of in turns with the child (a block of full-rate is about 150 KB).
PIPE_BYTES = 1 << 20

#: Fields of a block, in order: edges (3), gyro bytes (2), truth (6).
_FIELDS = (
    "edge_cycle", "edge_line", "edge_level", "gyro_cycle", "gyro_value",
    "truth_cycle", "truth_x_c_m", "truth_y_c_m", "truth_x_r_m", "truth_y_r_m",
    "truth_heading_rad",
)  # fmt: skip
_TYPES = (np.int64, np.uint8, np.uint8, np.int64, np.uint8, np.int64, *[np.float64] * 5)
#: Which count of a block's header each field has: edges 0, gyro bytes 1, truth samples 2.
_GROUP = (0, 0, 0, 1, 1, 2, 2, 2, 2, 2, 2)
#: The order of the fields in a message: the 8-byte ones first, so that every array is
#: aligned in the received bytes.
_LAYOUT = sorted(range(len(_FIELDS)), key=lambda f: np.dtype(_TYPES[f]).itemsize, reverse=True)
#: A message's header: int64 end cycle (-1: the child failed, a traceback follows), counts of
#: edges, gyro bytes and truth samples, bytes of truth.tum rows (-1: none).
_HEADER = 5


def _pack(end: int, out: Handout, rows: TumRows | None) -> bytes:
    """One block as a message: the header, every field's raw bytes, the rows' ends and text."""
    arrays = [getattr(out, _FIELDS[f]) for f in _LAYOUT]
    counts = [out.edge_cycle.size, out.gyro_cycle.size, out.truth_cycle.size]
    text = -1 if rows is None else len(rows.data)
    head = np.array([end, *counts, text], np.int64)
    ends = [] if rows is None else [rows.ends.astype(np.int64).tobytes()]
    tail = [] if rows is None else [rows.data]
    data = [np.ascontiguousarray(a).tobytes() for a in arrays]
    return b"".join([head.tobytes(), *data, *ends, *tail])


class _Block:
    """A block received: its end cycle, every field (read-only views of the message) and the
    truth.tum rows of its truth samples (or ``None``)."""

    def __init__(self, msg: bytes) -> None:
        head = np.frombuffer(msg, np.int64, _HEADER).tolist()
        self.end: int = head[0]
        counts, text = head[1:4], head[4]
        fields: list[Any] = [None] * len(_FIELDS)
        at = 8 * _HEADER
        for f in _LAYOUT:
            n = counts[_GROUP[f]]
            fields[f] = np.frombuffer(msg, _TYPES[f], n, at)
            at += n * np.dtype(_TYPES[f]).itemsize
        self.fields = fields
        self.rows: TumRows | None = None
        if text >= 0:
            n = counts[2]
            ends = np.frombuffer(msg, np.int64, n, at)
            self.rows = TumRows(msg[at + 8 * n : at + 8 * n + text], ends)


def _serve(conn: Connection, args: tuple[Any, ...], block: int, rows: _RowsOf | None) -> None:
    """The child: advance a world block by block and send each block; the pipe's buffer
    holds it back (a send waits while the rig has not taken the blocks before)."""
    try:
        world = World(*args)
        while True:
            end = world.cycle + block
            c = world.hand_out(end)
            conn.send_bytes(_pack(end, c, None if rows is None else rows(c)))
    except (EOFError, BrokenPipeError, ConnectionResetError, KeyboardInterrupt):
        return
    except BaseException:
        with contextlib.suppress(BrokenPipeError, OSError):
            failed = np.array([-1, 0, 0, 0, -1], np.int64).tobytes()
            conn.send_bytes(failed + traceback.format_exc().encode())


class _RowsOf:
    """The truth.tum rows of a hand-out's truth (in the child, block after block)."""

    def __init__(self, point: str, clock_hz: int) -> None:
        self.frame = BoardFrame(point)
        self.clock_hz = clock_hz

    def __call__(self, c: Handout) -> TumRows:
        truth = Truth(
            c.truth_cycle, c.truth_x_c_m, c.truth_y_c_m, c.truth_x_r_m, c.truth_y_r_m,
            c.truth_heading_rad,
        )  # fmt: skip
        return self.frame.tum_rows(truth, self.clock_hz)


def _widen(conn: Connection) -> None:
    """Ask for a pipe buffer of :data:`PIPE_BYTES` (where the system has the call)."""
    setsize = getattr(fcntl, "F_SETPIPE_SZ", None) if fcntl is not None else None
    if setsize is not None:
        with contextlib.suppress(OSError):
            fcntl.fcntl(conn.fileno(), setsize, PIPE_BYTES)


class RemoteWorld:
    """The hand-out of ``world``'s run, computed by a child process.

    Args:
        world: the rig's world (its arguments are the child's; it is never advanced here).
        args: the arguments ``world`` was built with.
        truth_point: the child also formats the truth's ``truth.tum`` rows of this point
            (``centre`` or ``odometer``, :class:`BoardFrame`); ``None``: it does not.
    """

    def __init__(self, world: World, args: tuple[Any, ...], truth_point: str | None = None) -> None:
        self.world = world
        self._step = world.step_cycles
        block = -(-round(BLOCK_S * world.clock_hz) // self._step) * self._step
        ctx: Any = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
        self._conn, child = ctx.Pipe(duplex=False)
        _widen(child)
        rows = None if truth_point is None else _RowsOf(truth_point, world.clock_hz)
        self._proc = ctx.Process(target=_serve, args=(child, args, block, rows), daemon=True)
        self._proc.start()
        child.close()
        self._cursor = 0  # first cycle not handed out
        self._end = 0  # first cycle not received
        self._blocks: list[_Block] = []  # not wholly handed out
        self._empty = [np.zeros(0, t) for t in _TYPES]

    @property
    def cycle(self) -> int:
        """First cycle not handed out yet."""
        return self._cursor

    @property
    def step_boundary(self) -> int:
        return -(-self._cursor // self._step) * self._step

    def _receive(self, until: int) -> None:
        """Take the blocks up to ``until`` (waiting for them), and any other that is ready
        (so that the child, blocked sending it, goes on computing the next)."""
        conn = self._conn
        while self._end < until or (len(self._blocks) < BLOCKS_AHEAD and conn.poll()):
            try:
                msg = conn.recv_bytes()
            except EOFError:
                raise RigError("the world's process ended") from None
            blk = _Block(msg)
            if blk.end < 0:
                raise RigError(f"the world's process failed:\n{msg[8 * _HEADER :].decode()}")
            self._end = blk.end
            self._blocks.append(blk)

    def _slice(self, a: int, b: int) -> tuple[list[Any], TumRows | None]:
        """Each field's values with ``a <= cycle < b`` (``b`` received), and their truth.tum
        rows (if the child formats them)."""
        parts: list[list[Any]] = [[] for _ in _FIELDS]
        rows: list[TumRows] = []
        for blk in self._blocks:
            fields = blk.fields
            for group, idx in ((0, (0, 1, 2)), (3, (3, 4)), (5, (5, 6, 7, 8, 9, 10))):
                cyc = fields[group]
                if not cyc.size or cyc[-1] < a or cyc[0] >= b:
                    continue
                i, j = int(cyc.searchsorted(a)), int(cyc.searchsorted(b))
                for f in idx:
                    parts[f].append(fields[f][i:j])
                if group == 5 and blk.rows is not None:
                    rows.append(blk.rows.select(i, j))
        out: list[Any] = []
        for f, p in enumerate(parts):
            if len(p) == 1:
                out.append(p[0])
            elif p:
                out.append(np.concatenate(p))
            else:
                out.append(self._empty[f])
        return out, (TumRows.concatenate(rows) if rows else None)

    def hand_out(self, until_cycle: int) -> tuple[Handout, TumRows | None]:
        """Everything with ``cycle < until_cycle`` not handed out before, and the truth.tum
        rows of its truth samples (when the child formats them)."""
        self._receive(until_cycle)
        fields, rows = self._slice(self._cursor, until_cycle)
        self._cursor = until_cycle
        while self._blocks and self._blocks[0].end <= until_cycle:  # wholly handed out
            self._blocks.pop(0)
        return Handout(*fields), rows

    def peek_edges(self, until_cycle: int) -> tuple[I64, U8, U8]:
        """The edges not handed out yet before ``until_cycle`` (as :meth:`World.peek_edges`)."""
        self._receive(until_cycle)
        (cyc, line, lvl, *_), _rows = self._slice(self._cursor, until_cycle)
        return cyc, line, lvl

    def refuse(self, what: str) -> None:
        raise RigError(
            f"{what}: the world runs ahead in a second process (world_process=True) and "
            "cannot react; build the rig without it"
        )

    def close(self) -> None:
        """Stop the child (idempotent)."""
        # The child holds nothing to save: it may be blocked sending a block, so end it.
        self._conn.close()
        if self._proc.is_alive():
            self._proc.terminate()
        self._proc.join()
