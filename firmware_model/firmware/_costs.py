"""Cortex-M4 cycle costs of every core routine, per path, measured from the C core.

These are the *function body* costs of the C core (``firmware_model/c``) that the handlers call
(the NVIC's 12-cycle entry and 10-cycle exit, and the device handlers' own register accesses,
are added by the MCU model and :mod:`._devcosts`). Every number here comes from
``cycles_m4.json`` beside this file: the C core built with ``arm-none-eabi-gcc -mcpu=cortex-m4
-mthumb -O2``, run under the Unicorn emulator on fixed inputs, each executed instruction priced
with the Cortex-M4 timings of Arm DDI 0439 ("Cortex-M4 instructions and cycle counts") plus the
flash wait states of a 168 MHz STM32F4 behind its ART accelerator (RM0090 section 3.5); the
model and its sources are in :mod:`firmware_model.c._cycles`. ``opws cycles --write``
regenerates the table; a test compares it with a fresh measurement wherever the cross compiler
and the emulator are installed (CI installs both), and another checks that every cost below is
within 10 % of the measured call it stands for.

Where the model composes a cost (a gyro frame = 4 hunted + 32 collected bytes + the 36th
byte's path; a resynchronisation = a base + a cost per scanned and per CRC byte), the parts are
chosen from the measurements so that the sums reproduce the measured calls: the middle of a
range where one constant stands for several measured paths, a least-squares fit where the cost
grows with a count. The operation counts of the step (:func:`step_ops`) describe its structure;
the cycles are measured per path.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from importlib.resources import files
from pathlib import Path
from typing import Any, Final

#: The measured table (``opws cycles --write``): found through the package, not ``__file__``,
#: which a compiled build sets to the place of its shared library.
TABLE_PATH: Final = Path(str(files("firmware_model.firmware").joinpath("cycles_m4.json")))


def _load() -> dict[str, Any]:
    doc: dict[str, Any] = json.loads(TABLE_PATH.read_text(encoding="utf-8"))
    if doc.get("format") != "opws-cycles":
        raise ValueError(f"{TABLE_PATH}: not an opws-cycles table")
    return doc


TABLE: Final = _load()
_H: Final[dict[str, dict[str, Any]]] = TABLE["handlers"]
_FIT: Final[dict[str, dict[str, float]]] = TABLE["fits"]


@dataclass(frozen=True)
class Cost:
    """A cycle cost.

    Attributes:
        cycles: Cortex-M4 cycles of the function body on this path.
        reason: where the number comes from.
    """

    cycles: int
    reason: str


def _measured(name: str) -> int:
    return int(_H[name]["cycles"])


def _mid(*names: str) -> int:
    """The middle of the measured range of several paths (each stays within 10 % of it)."""
    lo = min(int(_H[n]["min_cycles"]) for n in names)
    hi = max(int(_H[n]["cycles"]) for n in names)
    return (lo + hi + 1) // 2


def _why(*names: str) -> str:
    parts = [
        f"{n} {_H[n]['min_cycles']}..{_H[n]['cycles']} cycles, {_H[n]['instructions']} instructions"
        for n in names
    ]
    return "measured on the Cortex-M4 build (cycles_m4.json): " + "; ".join(parts)


# ---- encoders ------------------------------------------------------------------------------

QUAD_EDGE: Final = Cost(
    _mid("quad_edge", "quad_edge_still"),
    "opws_quad_edge, a legal or unchanged transition: " + _why("quad_edge", "quad_edge_still"),
)
QUAD_EDGE_ILLEGAL: Final = Cost(
    _measured("quad_edge_illegal"),
    "opws_quad_edge, both pins changed: " + _why("quad_edge_illegal"),
)
TIMER_READ: Final = Cost(_mid("timer_read"), "opws_timer_read: " + _why("timer_read"))

# ---- gyro receiver -------------------------------------------------------------------------

GYRO_DELTA: Final = Cost(
    _mid("gyro_delta"), "opws_add_gyro_delta (the sink): " + _why("gyro_delta")
)
F32_TO_BA64: Final = Cost(
    _mid("gyro_word") - GYRO_DELTA.cycles,
    "opws_add_gyro_word less GYRO_DELTA: the float32 -> BA64 conversion; " + _why("gyro_word"),
)
RX_HUNT: Final = Cost(
    _mid("rx_hunt"), "opws_gyro_feed_byte while hunting the header: " + _why("rx_hunt")
)
RX_COLLECT: Final = Cost(
    _mid("rx_collect", "rx_collect_tail"),
    "opws_gyro_feed_byte inside a frame: " + _why("rx_collect", "rx_collect_tail"),
)
#: The 36th byte's common part: the cheapest CRC-valid end (a format refusal) less a byte.
FRAME_CHECK: Final = Cost(
    _measured("rx_frame_refuse_format") - RX_COLLECT.cycles,
    "36th byte, CRC compare and format check (the format refusal's path less RX_COLLECT): "
    + _why("rx_frame_refuse_format"),
)
FRAME_ACCEPT: Final = Cost(
    _measured("rx_frame_accept") - RX_COLLECT.cycles - FRAME_CHECK.cycles - GYRO_DELTA.cycles,
    "36th byte of an accepted frame less RX_COLLECT, FRAME_CHECK and the sink: the six "
    "NaN/Inf checks, sequence bookkeeping, float32 -> BA64; " + _why("rx_frame_accept"),
)
#: Each refusing end of the 36th byte beyond FRAME_CHECK (``crc``: folded into RESYNC_BASE).
FRAME_REFUSE: Final[dict[str, Cost]] = {
    reason: Cost(
        max(0, _measured(f"rx_frame_refuse_{reason}") - RX_COLLECT.cycles - FRAME_CHECK.cycles),
        f"36th byte refused ({reason}) less RX_COLLECT and FRAME_CHECK: "
        + _why(f"rx_frame_refuse_{reason}"),
    )
    for reason in ("format", "stuck", "nan", "status", "range")
}
FRAME_REFUSE["crc"] = Cost(0, "a CRC failure's refusal: folded into RESYNC_BASE (fit)")
RESYNC_BASE: Final = Cost(
    round(_FIT["resync"]["base"]) - FRAME_CHECK.cycles,
    "after a CRC failure, less FRAME_CHECK: least-squares fit over rx_frame_crc "
    f"({_H['rx_frame_crc']['min_cycles']}..{_H['rx_frame_crc']['cycles']} cycles, 8 calls)",
)
RESYNC_PER_KEPT: Final = Cost(
    round(_FIT["resync"]["per_kept"]),
    "per byte kept after the next header, moved to the buffer start (fit over rx_frame_crc; "
    "the scan for that header, 35 - kept bytes, is folded into the base)",
)
RX_CRC_PER_BYTE: Final = Cost(
    round(_FIT["resync"]["per_crc_byte"]),
    "per kept byte re-entered into the CRC (fit over rx_frame_crc)",
)
CHUNK_BASE: Final = Cost(
    max(0, round(_FIT["chunk"]["base"])),
    "opws_gyro_feed per chunk: least-squares fit over the gyro_chunk_* paths",
)
CHUNK_SKIP: Final = Cost(
    round(_FIT["chunk"]["per_skipped"]), "per garbage byte skipped while hunting (fit)"
)
CHUNK_CALL: Final = Cost(
    round(_FIT["chunk"]["per_byte_call"]),
    "per byte through the byte path, beyond its RX_HUNT/RX_COLLECT (the call; fit)",
)
CHUNK_FRAME: Final = Cost(
    round(_FIT["chunk"]["per_whole_frame"]),
    "a whole frame taken in one piece, before FRAME_CHECK: CRC of 28 bytes, 36-byte copy (fit)",
)
CHUNK_CRC_MISS: Final = Cost(
    round(_FIT["chunk"]["per_crc_miss"]),
    "a header whose whole-frame CRC fails, before the byte path takes over (fit)",
)

# ---- the odometry step ---------------------------------------------------------------------

SIN_COS: Final = Cost(
    _mid("sin_cos"), "opws_sin_cos_q62 (9 inlined 64x64 products): " + _why("sin_cos")
)
DERIVE: Final = Cost(
    _mid("derive"),
    "opws_derive: two wheel constants (128-bit products, uint64 divisions by __aeabi_uldivmod), "
    "sec/tan of alpha, sin/cos of the unit yaw and the 2x2 reading inverse, Q scales, the "
    "stall check's levers (sin/cos of both angles again) and thresholds: " + _why("derive"),
)
BIAS_STEP: Final = Cost(
    _mid("step_bias_estimating"),
    "a step while estimating the bias (the pose held): " + _why("step_bias_estimating"),
)
BIAS_FINISH: Final = Cost(
    _measured("step_bias_finish") - BIAS_STEP.cycles,
    "the last estimating step less BIAS_STEP: the int64 division (__aeabi_ldivmod); "
    + _why("step_bias_finish"),
)
SET_POSE: Final = Cost(
    _mid("step_set_pose_odometer") - _mid("step_exact_odometer"),
    "a pending set_pose applied by the step (sin/cos of the new heading, shifts): "
    + _why("step_set_pose_odometer", "step_exact_odometer"),
)
SET_POSE_CENTRE: Final = Cost(
    _mid("step_set_pose_centre") - _mid("step_exact_centre") - SET_POSE.cycles,
    "its lever arm back from the set centre to the odometer origin: "
    + _why("step_set_pose_centre", "step_exact_centre"),
)

_METHODS: Final = ("euler", "midpoint", "exact")


@dataclass(frozen=True)
class StepOps:
    """Operation counts of one odometry step on one path (checked by the tests).

    Attributes:
        mul64, mac64, mul32x64, mac32x64: calls of each arithmetic primitive.
        sin_cos: calls of the sin/cos routine (its own operations not included above).
    """

    mul64: int
    mac64: int
    mul32x64: int
    mac32x64: int
    sin_cos: int


def step_ops(method: int, centre: bool) -> StepOps:
    """Operations of a running (not bias-estimating) step without a pending set_pose.

    Args:
        method: 0 euler, 1 midpoint, 2 exact (the ``integration`` parameter).
        centre: the reported point is the robot centre (``pose_point`` = 1).

    Every path: gyro scale (MUL32X64), rotation in radians (MUL64), wheel travel x/y (2
    MUL32X64), lever compensation x/y (2 MUL32X64), the reading inverse in the body frame
    (2 MAC64), rotation into the field frame (2 MAC64), sin/cos of the new heading (SIN_COS),
    vx, vy, omega (3 MUL64). Midpoint and exact: sin/cos at mid-step (SIN_COS). Exact:
    sinc(phi/2) (5 MUL64) and its application (2 MUL64). Centre: lever arm at the output (2
    MAC32X64). The stall check adds two products (lever x rotation) only on a turning step
    of a wheel that has not moved (``FixedOdometry._stall_check``); a rolling wheel's path,
    the one measured, adds a compare and three stores per wheel.
    """
    mul64 = 1 + 3
    mac64 = 2 + 2
    mul32x64 = 1 + 2 + 2
    mac32x64 = 2 if centre else 0
    sin_cos = 1 if method == 0 else 2
    if method == 2:
        mul64 += 5 + 2
    return StepOps(mul64, mac64, mul32x64, mac32x64, sin_cos)


def step_cost(method: int, centre: bool) -> Cost:
    """Cycles of a running step on the path (method, reported point), measured."""
    name = f"step_{_METHODS[method]}_{'centre' if centre else 'odometer'}"
    ops = step_ops(method, centre)
    return Cost(
        _mid(name),
        f"opws_step, {_METHODS[method]}, {'centre' if centre else 'odometer'} point "
        f"({ops.mul64} MUL64 + {ops.mac64} MAC64 + {ops.mul32x64} MUL32X64 + "
        f"{ops.mac32x64} MAC32X64 + {ops.sin_cos} SIN_COS, inlined): " + _why(name),
    )


def set_pose_cost(centre: bool) -> int:
    """Extra cycles of a step that applies a pending set_pose."""
    return SET_POSE.cycles + (SET_POSE_CENTRE.cycles if centre else 0)


def all_costs() -> dict[str, Cost]:
    """Every named cost of this module (for the docs and the integration phase)."""
    table = {name: value for name, value in globals().items() if isinstance(value, Cost)}
    for reason, cost in FRAME_REFUSE.items():
        table[f"FRAME_REFUSE_{reason.upper()}"] = cost
    for method, name in enumerate(_METHODS):
        for centre in (False, True):
            key = f"STEP_{name.upper()}_{'CENTRE' if centre else 'ODOMETER'}"
            table[key] = step_cost(method, centre)
    return dict(sorted(table.items()))
