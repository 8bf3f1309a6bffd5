"""One program, three runs: the Python model, the host build (ctypes) and the Cortex-M4 build
(the Unicorn emulator) of the C core, with identical integers expected from all three.

An odometry *program* is a flat int64 sequence of operations (``harness/opws_batch.h``):
``STEP cx cy``, ``WORD w``, ``DELTA d``, ``SET_POSE x y h``, ``CLEAR`` and ``POKE xr yr th``
(jump the state, for near-overflow tests). Each STEP yields a row of :data:`ROW_COLUMNS`.
:func:`run_model` runs a program on :class:`~firmware_model.firmware.FixedOdometry`;
:class:`HostCore` and :class:`TargetCore` run it on the C core with the same interface.
"""

from __future__ import annotations

import ctypes
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from firmware_model.c._target import Target
from firmware_model.firmware._config import Derived, OdometryConfig
from firmware_model.firmware._errors import FixedPointOverflowError
from firmware_model.firmware._gyro import GyroCounters, GyroReceiver
from firmware_model.firmware._intmath import MASK32, wrap_i64
from firmware_model.firmware._odometry import FixedOdometry
from firmware_model.firmware._trig import sin_cos_q62

OP_STEP, OP_WORD, OP_DELTA, OP_SET_POSE, OP_CLEAR, OP_POKE = 1, 2, 3, 4, 5, 6
_OPERANDS = {OP_STEP: 2, OP_WORD: 1, OP_DELTA: 1, OP_SET_POSE: 3, OP_CLEAR: 0, OP_POKE: 3}

#: Columns of a row; the first is the step's status (0 ok, 1 overflow).
ROW_COLUMNS = (
    "status",
    "x_q24",
    "y_q24",
    "heading_ba64",
    "origin_x_q24",
    "origin_y_q24",
    "x_um",
    "y_um",
    "heading_ba32",
    "vx_umps",
    "vy_umps",
    "omega_uradps",
    "count_x",
    "count_y",
    "gyro_sum_ba32",
    "flags",
    "gyro_refused",
    "count_jumps_x",
    "count_jumps_y",
    "bias_state",
    "bias_steps_done",
    "bias_steps_total",
    "bias_restarts",
    "bias_nradps",
    "steps",
)
ROW = len(ROW_COLUMNS)
#: Columns that :func:`run_model` fills on every row in ``lean`` mode (the state itself).
LEAN_COLUMNS = (0, 1, 2, 3, 4, 5, 9, 10, 11)

#: The raw parameters of ``opws_params_t``, in its order (protocol catalogue names).
PARAM_ORDER = (
    "step_us",
    "integration",
    "counts_per_rev_x",
    "counts_per_rev_y",
    "wheel_diameter_x_m",
    "wheel_diameter_y_m",
    "dir_x",
    "dir_y",
    "k_x",
    "k_y",
    "alpha_rad",
    "x_wheel_offset_m",
    "y_wheel_offset_m",
    "centre_x_m",
    "centre_y_m",
    "pose_point",
    "gyro_scale",
    "gyro_bias_radps",
    "bias_time_ms",
    "gyro_timeout_ms",
    "unit_yaw_rad",
)
#: int64 words of the derived constants (``OPWS_BATCH_DERIVED``).
DERIVED_WORDS = 28
#: Gyro receiver counters as the C harness returns them (then bytes held, flags).
GYRO_COUNTERS = tuple(GyroCounters().as_dict())


def derived_words(d: Derived) -> list[int]:
    """The derived constants as the int64 words of ``opws_batch_odometry`` (field order)."""
    return [int(v) for v in d.as_dict().values()]


def param_words(config: OdometryConfig) -> list[int]:
    return [config.values[name] for name in PARAM_ORDER]


def _full_row(core: FixedOdometry, status: int) -> list[int]:
    st = core.internal()
    pose = core.pose_raw()
    vel = core.velocity_raw()
    raw = core.raw_totals()
    bias = core.bias()
    return [
        status,
        st.x_q24,
        st.y_q24,
        wrap_i64(st.heading_ba64),
        st.origin_x_q24,
        st.origin_y_q24,
        pose.x_um,
        pose.y_um,
        pose.heading_ba32,
        vel.vx_umps,
        vel.vy_umps,
        vel.omega_uradps,
        raw.count_x,
        raw.count_y,
        raw.gyro_sum_ba32,
        core.flags(),
        core.gyro_refused & MASK32,
        core.count_jumps[0] & MASK32,
        core.count_jumps[1] & MASK32,
        int(bias.state),
        bias.steps_done,
        bias.steps_total,
        bias.restarts & MASK32,
        bias.bias_nradps,
        core.steps & MASK32,
    ]


def run_model(
    config: OdometryConfig,
    counts0: tuple[int, int],
    ops: Sequence[int],
    full_every: int = 1,
) -> list[list[int]]:
    """Run a program on the Python model; one row per STEP.

    Args:
        full_every: every this many steps a full row (all columns, through the public API);
            the other rows hold only the values of :data:`LEAN_COLUMNS`, in that order -- the
            state itself, read cheaply, for long differential runs.
    """
    core = FixedOdometry(config, counts0)
    rows: list[list[int]] = []
    i = 0
    n = len(ops)
    step = core.step
    while i < n:
        op = ops[i]
        if op == OP_STEP:
            try:
                step(ops[i + 1], ops[i + 2])
                status = 0
            except FixedPointOverflowError:
                status = 1
            i += 3
            if len(rows) % full_every == 0:
                rows.append(_full_row(core, status))
            else:
                vx, vy, w = core.velocity_raw()
                rows.append(
                    [
                        status,
                        core._px,
                        core._py,
                        wrap_i64(core._th),
                        core._xr,
                        core._yr,
                        vx,
                        vy,
                        w,
                    ]
                )
        elif op == OP_DELTA:
            core.add_gyro_delta(ops[i + 1])
            i += 2
        elif op == OP_WORD:
            core.add_gyro_word(ops[i + 1])
            i += 2
        elif op == OP_SET_POSE:
            core.set_pose(ops[i + 1], ops[i + 2], ops[i + 3])
            i += 4
        elif op == OP_CLEAR:
            core.clear_latched()
            i += 1
        elif op == OP_POKE:
            xr, yr, th = ops[i + 1], ops[i + 2], ops[i + 3]
            core._xr, core._yr = xr, yr
            core._th = th & ((1 << 64) - 1)
            core._sin, core._cos = sin_cos_q62(th)
            core._px, core._py = xr, yr
            i += 4
        else:
            raise ValueError(f"bad opcode {op} at {i}")
    return rows


def run_model_gyro(data: bytes, yaw_axis: int = 2) -> tuple[list[int], list[int]]:
    """The Python receiver on a byte stream (by chunks, its fast path): deltas, counters."""
    deltas: list[int] = []

    def sink(delta: int) -> int:
        deltas.append(delta)
        return 0

    rx = GyroReceiver(sink, yaw_axis)
    rx.feed_chunk(data)
    counters = [*rx.counters.as_dict().values(), rx.buffered, rx.flags()]
    return deltas, counters


def count_rows(ops: Sequence[int]) -> int:
    """Rows a program yields (its STEP operations)."""
    i = rows = 0
    while i < len(ops):
        op = ops[i]
        rows += op == OP_STEP
        i += 1 + _OPERANDS[op]
    return rows


def _i64(values: Sequence[int]) -> NDArray[np.int64]:
    try:
        return np.array(values, dtype=np.int64)
    except OverflowError:  # uint64 bit patterns among them
        return np.array([wrap_i64(int(v)) for v in values], dtype=np.int64)


class HostCore:
    """The host build of the core and its batch interface, through ctypes.

    Args:
        library: the shared library of :func:`firmware_model.c._build.build_host_library`.
    """

    def __init__(self, library: Path) -> None:
        lib = ctypes.CDLL(str(library))
        p = ctypes.c_void_p
        u32 = ctypes.c_uint32
        i32 = ctypes.c_int32
        lib.opws_batch_odometry.argtypes = [p, i32, i32, p, u32, p, u32]
        lib.opws_batch_odometry.restype = i32
        lib.opws_batch_derive.argtypes = [p, p]
        lib.opws_batch_derive.restype = i32
        lib.opws_batch_gyro.argtypes = [p, u32, u32, p, u32, p]
        lib.opws_batch_gyro.restype = i32
        lib.opws_batch_products.argtypes = [u32, p, u32, p]
        lib.opws_batch_products.restype = None
        lib.opws_batch_units.argtypes = [p, u32, p, p, p, u32, p]
        lib.opws_batch_units.restype = None
        lib.opws_batch_quad.argtypes = [p, u32, u32, i32, p, p]
        lib.opws_batch_quad.restype = i32
        lib.opws_pose_frame.argtypes = [p, ctypes.c_uint8, u32, u32, ctypes.c_uint16, i32, i32, i32]
        lib.opws_pose_frame.restype = u32
        lib.opws_crc32_hdlc.argtypes = [p, u32, u32]
        lib.opws_crc32_hdlc.restype = u32
        self.lib = lib

    def derive(self, params: Sequence[int]) -> tuple[int, list[int]]:
        """``opws_derive`` of raw parameters (:data:`PARAM_ORDER`): status, derived words."""
        arr = np.array(params, dtype=np.int32)
        out = np.zeros(DERIVED_WORDS, dtype=np.int64)
        rc = self.lib.opws_batch_derive(arr.ctypes.data, out.ctypes.data)
        return int(rc), [int(v) for v in out]

    def odometry(
        self,
        derived: Sequence[int],
        counts0: tuple[int, int],
        ops: Sequence[int] | NDArray[np.int64],
    ) -> NDArray[np.int64]:
        """Run a program; an (steps, ROW) int64 array."""
        prog = ops if isinstance(ops, np.ndarray) else _i64(ops)
        prog = np.ascontiguousarray(ops if isinstance(ops, np.ndarray) else _i64(ops), np.int64)
        n_rows = count_rows(ops if isinstance(ops, list) else prog.tolist())
        rows = np.zeros((max(n_rows, 1), ROW), dtype=np.int64)
        d = _i64(derived)
        got = self.lib.opws_batch_odometry(
            d.ctypes.data,
            counts0[0],
            counts0[1],
            prog.ctypes.data,
            prog.size,
            rows.ctypes.data,
            n_rows,
        )
        if got != n_rows:
            raise ValueError(f"opws_batch_odometry returned {got}, expected {n_rows} rows")
        return rows[:n_rows]

    def gyro(self, data: bytes, yaw_axis: int = 2) -> tuple[list[int], list[int]]:
        buf = np.frombuffer(data, dtype=np.uint8).copy() if data else np.zeros(1, np.uint8)
        cap = len(data) // 36 + 1
        deltas = np.zeros(cap, dtype=np.int64)
        counters = np.zeros(12, dtype=np.uint32)
        n = self.lib.opws_batch_gyro(
            buf.ctypes.data, len(data), yaw_axis, deltas.ctypes.data, cap, counters.ctypes.data
        )
        if n < 0:
            raise ValueError(f"opws_batch_gyro returned {n}")
        return [int(v) for v in deltas[:n]], [int(v) for v in counters]

    def products(self, kind: int, args: NDArray[np.int64]) -> NDArray[np.int64]:
        """kind 0 mul64, 1 mac64, 2 mul32x64, 3 mac32x64 over (n, 5) args: (n, 2) (r, ovf)."""
        a = np.ascontiguousarray(args, dtype=np.int64)
        out = np.zeros((a.shape[0], 2), dtype=np.int64)
        self.lib.opws_batch_products(kind, a.ctypes.data, a.shape[0], out.ctypes.data)
        return out

    def units(
        self, words: NDArray[np.uint32], angles: NDArray[np.uint64]
    ) -> tuple[NDArray[np.int64], NDArray[np.int32], NDArray[np.int64]]:
        """f32 -> BA64 (values, valid) and sin/cos (n, 2) of the angles."""
        w = np.ascontiguousarray(words, dtype=np.uint32)
        a = np.ascontiguousarray(angles, dtype=np.uint64)
        ba = np.zeros(w.size, dtype=np.int64)
        valid = np.zeros(w.size, dtype=np.int32)
        sc = np.zeros((a.size, 2), dtype=np.int64)
        self.lib.opws_batch_units(
            w.ctypes.data,
            w.size,
            ba.ctypes.data,
            valid.ctypes.data,
            a.ctypes.data,
            a.size,
            sc.ctypes.data,
        )
        return ba, valid, sc

    def quad(self, abs_: Sequence[int], ab0: int, count0: int) -> tuple[list[int], list[int]]:
        ab = np.array(abs_, dtype=np.uint8)
        steps = np.zeros(max(ab.size, 1), dtype=np.int32)
        state = np.zeros(4, dtype=np.int32)
        self.lib.opws_batch_quad(
            ab.ctypes.data, ab.size, ab0, count0, steps.ctypes.data, state.ctypes.data
        )
        return [int(v) for v in steps[: ab.size]], [int(v) for v in state]

    def pose_frame(
        self, seq: int, pose_seq: int, t_us: int, status: int, x: int, y: int, h: int
    ) -> bytes:
        out = (ctypes.c_uint8 * 64)()
        n = self.lib.opws_pose_frame(out, seq, pose_seq, t_us, status, x, y, h)
        return bytes(out[:n])


class TargetCore:
    """The Cortex-M4 build and its batch interface, run under the emulator (:class:`Target`).

    Args:
        target: the loaded image (:class:`firmware_model.c._target.Target`).
    """

    def __init__(self, target: Target) -> None:
        self.target = target

    def derive(self, params: Sequence[int]) -> tuple[int, list[int]]:
        t = self.target
        t.reset_scratch()
        p = t.put(np.array(params, dtype=np.int32).tobytes())
        out = t.alloc(DERIVED_WORDS * 8)
        rc = t.call("opws_batch_derive", p, out) & 0xFFFFFFFF
        words = np.frombuffer(t.read(out, DERIVED_WORDS * 8), dtype=np.int64)
        return (rc - (1 << 32) if rc >= 1 << 31 else rc), [int(v) for v in words]

    def odometry(
        self, derived: Sequence[int], counts0: tuple[int, int], ops: Sequence[int]
    ) -> NDArray[np.int64]:
        t = self.target
        t.reset_scratch()
        prog = _i64(ops)
        n_rows = count_rows(prog.tolist())
        d = t.put(_i64(derived).tobytes())
        p = t.put(prog.tobytes())
        rows = t.alloc(max(n_rows, 1) * ROW * 8)
        got = (
            t.call("opws_batch_odometry", d, counts0[0], counts0[1], p, prog.size, rows, n_rows)
            & 0xFFFFFFFF
        )
        if got != n_rows:
            raise ValueError(f"opws_batch_odometry returned {got}, expected {n_rows} rows")
        return np.frombuffer(t.read(rows, n_rows * ROW * 8), dtype=np.int64).reshape(n_rows, ROW)

    def gyro(self, data: bytes, yaw_axis: int = 2) -> tuple[list[int], list[int]]:
        t = self.target
        t.reset_scratch()
        cap = len(data) // 36 + 1
        buf = t.put(data)
        deltas = t.alloc(cap * 8)
        counters = t.alloc(12 * 4)
        n = t.call("opws_batch_gyro", buf, len(data), yaw_axis, deltas, cap, counters) & 0xFFFFFFFF
        if n >= 1 << 31:
            raise ValueError(f"opws_batch_gyro returned {n - (1 << 32)}")
        got = np.frombuffer(t.read(deltas, n * 8), dtype=np.int64)
        cnt = np.frombuffer(t.read(counters, 48), dtype=np.uint32)
        return [int(v) for v in got], [int(v) for v in cnt]

    def units(
        self, words: NDArray[np.uint32], angles: NDArray[np.uint64]
    ) -> tuple[NDArray[np.int64], NDArray[np.int32], NDArray[np.int64]]:
        t = self.target
        t.reset_scratch()
        w = t.put(np.ascontiguousarray(words, dtype=np.uint32).tobytes())
        a = t.put(np.ascontiguousarray(angles, dtype=np.uint64).tobytes())
        ba = t.alloc(words.size * 8)
        valid = t.alloc(words.size * 4)
        sc = t.alloc(angles.size * 16)
        t.call("opws_batch_units", w, words.size, ba, valid, a, angles.size, sc)
        return (
            np.frombuffer(t.read(ba, words.size * 8), dtype=np.int64),
            np.frombuffer(t.read(valid, words.size * 4), dtype=np.int32),
            np.frombuffer(t.read(sc, angles.size * 16), dtype=np.int64).reshape(-1, 2),
        )

    def pose_frame(
        self, seq: int, pose_seq: int, t_us: int, status: int, x: int, y: int, h: int
    ) -> bytes:
        t = self.target
        t.reset_scratch()
        out = t.alloc(64)
        n = t.call("opws_pose_frame", out, seq, pose_seq, t_us, status, x, y, h) & 0xFFFFFFFF
        return t.read(out, n)


def case_program(case: Mapping[str, Any]) -> tuple[OdometryConfig, tuple[int, int], list[int]]:
    """A golden-vector case (``opws vectors``) as a program: config, start counts, operations.

    Per step: its set_pose if any, its gyro words, STEP, CLEAR (the vector file's replay rule);
    row columns 1..15 are then the case's ``outputs`` columns.
    """
    config = OdometryConfig.from_raw(case["params"])
    events = {int(e[0]): e[1:] for e in case["set_pose"]}
    ops: list[int] = []
    for k, (cx, cy, words) in enumerate(case["inputs"]):
        if k in events:
            ops += [OP_SET_POSE, *events[k]]
        for w in words:
            ops += [OP_WORD, w]
        ops += [OP_STEP, cx, cy, OP_CLEAR]
    c0 = case["counts0"]
    return config, (int(c0[0]), int(c0[1])), ops
