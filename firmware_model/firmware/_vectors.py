"""Golden test vectors for a C port: generation, file I/O and bit-exact re-checking.

The file is one JSON object (format described in docs/fixed_point.md, "Golden vectors"):
the Q formats and rounding rules, the integer constants and the sin table, unit vectors of each
routine (float32 conversion, sin/cos, CRC, quadrature table, 16-bit unwrap, wheel constant,
a gyro byte stream) and several long odometry cases, each with its raw parameters, derived
constants, per-step inputs (counters, gyro words) and bit-exact per-step outputs.

All integers are JSON integers; 64-bit values are signed (int64 two's complement, so a BA64
heading above 2^63 appears negative) so that a reader with int64 integers can load them.
"""

from __future__ import annotations

import json
import math
import random
import struct
from collections.abc import Mapping
from dataclasses import asdict
from pathlib import Path
from typing import Any

from firmware_model.firmware._config import OdometryConfig, derive, wheel_constant
from firmware_model.firmware._crc import crc32_mpeg2
from firmware_model.firmware._encoder import QUAD_TABLE, unwrap16
from firmware_model.firmware._errors import VectorFormatError, VectorMismatchError
from firmware_model.firmware._gyro import GyroFrame, GyroReceiver, encode_frame
from firmware_model.firmware._intmath import wrap_i64
from firmware_model.firmware._odometry import FixedOdometry
from firmware_model.firmware._qformat import Q_FORMATS, ROUNDING, constants, f32_to_ba64
from firmware_model.firmware._synth import EXAMPLE_CALIBRATION, Motion, Sensors, make_run
from firmware_model.firmware._trig import SIN_TABLE_Q62, sin_cos_q62
from protocol.atomic import write_atomic

FORMAT = "opws-firmware-vectors"
VERSION = 1

INPUT_COLUMNS = ("count_x", "count_y", "gyro_words")
OUTPUT_COLUMNS = (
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
)

_Q30 = 1 << 30

#: name, what it exercises, raw parameters, seconds, motion, sensors, extra injections
_CASES: tuple[tuple[str, str, dict[str, int], float, Motion, Sensors, str], ...] = (
    (
        "euler_odometer",
        "euler, odometer origin reported, nominal calibration, turns and reversing",
        {"integration": 0, "pose_point": 0, "bias_time_ms": 0},
        5.0,
        Motion(speed_mps=1.5, spin_radps=1.0),
        Sensors(),
        "",
    ),
    (
        "midpoint_calibrated_centre",
        "midpoint, robot centre, k_x/k_y, alpha, unit yaw, wheel offsets, gyro scale and bias, "
        "dir_y -1",
        {**EXAMPLE_CALIBRATION, "integration": 1},
        5.0,
        Motion(speed_mps=1.5, spin_radps=2.0),
        Sensors(
            travel_per_count_m=(math.pi * 0.035 / 8192, math.pi * 0.035 / 8000),
            alpha_rad=0.0108,
            unit_yaw_rad=-0.0089,
            lever_m=(0.1234, -0.0876),
            gyro_bias_radps=1.2e-5,
        ),
        "",
    ),
    (
        "exact_spins_wrap",
        "exact, fast spins (heading wraps), counters across the int32 wrap, negative counts, "
        "set_pose while moving, the wheel unit yawed by 137.5 deg",
        {
            "integration": 2,
            "pose_point": 1,
            "alpha_rad": -7300,
            "unit_yaw_rad": 2400000,
            "centre_x_m": -210000,
            "centre_y_m": 95000,
            "x_wheel_offset_m": -45000,
            "y_wheel_offset_m": 61000,
            "k_x": round(0.9934 * _Q30),
            "bias_time_ms": 0,
        },
        5.0,
        Motion(speed_mps=1.5, spin_radps=8.0, reverse=0.6),
        Sensors(
            counts0=(2**31 - 300, -(2**31) + 250),
            lever_m=(-0.045, 0.061),
            alpha_rad=-0.0073,
            unit_yaw_rad=2.4,
        ),
        "set_pose",
    ),
    (
        "exact_bias_estimation",
        "exact, start-up bias estimation over 500 ms while still, noisy biased gyro",
        {
            "integration": 2,
            "pose_point": 1,
            "bias_time_ms": 500,
            "centre_x_m": 80000,
            "gyro_scale": round(0.9987 * _Q30),
        },
        5.0,
        Motion(still_s=0.6, spin_radps=2.5),
        Sensors(gyro_bias_radps=3.1e-3, gyro_noise_rad=2e-6),
        "",
    ),
    (
        "euler_5ms_faults",
        "euler at 5 ms, dir_x -1, alpha < 0, unit yaw at the end of its range, dropped frames, "
        "NaN/Inf/huge gyro words, a refused count jump",
        {
            "integration": 0,
            "pose_point": 1,
            "step_us": 5000,
            "dir_x": -1,
            "k_y": round(1.0042 * _Q30),
            "alpha_rad": -2500,
            "unit_yaw_rad": -3141592,
            "centre_y_m": 120000,
            "bias_time_ms": 0,
        },
        10.0,
        Motion(speed_mps=1.2, spin_radps=3.0),
        Sensors(drop_rate=0.01),
        "faults",
    ),
)


def _case(
    name: str,
    about: str,
    params: dict[str, int],
    seconds: float,
    motion: Motion,
    sensors: Sensors,
    inject: str,
    seed: int,
) -> dict[str, Any]:
    config = OdometryConfig.from_raw(params)
    step_us = config.values["step_us"]
    run = make_run(seed, seconds, step_us, motion, sensors)
    rows: list[list[Any]] = [[cx, cy, words] for cx, cy, words in run.iter_steps()]
    rng = random.Random(seed)
    set_pose: list[list[int]] = []
    if inject == "set_pose":
        for k in (len(rows) // 3, 2 * len(rows) // 3):
            set_pose.append(
                [
                    k,
                    rng.randint(-5_000_000, 5_000_000),
                    rng.randint(-5_000_000, 5_000_000),
                    rng.randint(-(2**31), 2**31 - 1),
                ]
            )
    if inject == "faults":
        for k, word in ((50, 0x7FC00000), (120, 0x7F800000), (200, 0xFF800000), (300, 0x40490FDB)):
            rows[k][2] = [*rows[k][2], word]
        jump = len(rows) // 2
        for row in rows[jump:]:
            row[0] = (row[0] + 100_000 + 2**31) % 2**32 - 2**31
    core = FixedOdometry(config, run.counts0)
    events = {k: (x, y, h) for k, x, y, h in set_pose}
    outputs = []
    for k, (cx, cy, words) in enumerate(rows):
        if k in events:
            core.set_pose(*events[k])
        for w in words:
            core.add_gyro_word(w)
        core.step(cx, cy)
        outputs.append(_outputs(core))
        core.clear_latched()
    return {
        "name": name,
        "about": about,
        "params": dict(config.values),
        "derived": derive(config).as_dict(),
        "counts0": list(run.counts0),
        "set_pose": set_pose,
        "inputs": rows,
        "outputs": outputs,
        "final": {
            "gyro_refused": core.gyro_refused,
            "count_jumps": list(core.count_jumps),
            "stalls": list(core.stalls),
            "bias": list(core.bias()),
        },
    }


def _outputs(core: FixedOdometry) -> list[int]:
    st = core.internal()
    pose = core.pose_raw()
    vel = core.velocity_raw()
    raw = core.raw_totals()
    return [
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
    ]


def _unit_vectors(seed: int) -> dict[str, Any]:
    rng = random.Random(seed)
    words = [
        0x00000000,
        0x80000000,
        0x00000001,
        0x807FFFFF,
        0x00800000,
        0x3A83126F,
        0xBA83126F,
        0x3F490FDA,
        0x3F490FDB,
        0x3F800000,
        0x7F7FFFFF,
        0x7F800000,
        0xFF800000,
        0x7FC00000,
        0x7F800001,
        0x1F800000,
        0x20000000,
    ]
    words += [rng.getrandbits(32) for _ in range(200)]
    words += [
        rng.getrandbits(23) | rng.randint(90, 126) << 23 | rng.getrandbits(1) << 31
        for _ in range(200)
    ]
    angles = [0, 1 << 62, 1 << 63, 3 << 62, (1 << 53) - 1, 1 << 53, (1 << 64) - 1]
    angles += [rng.getrandbits(64) for _ in range(300)]
    crc_data = [b"", b"123456789", bytes(range(256)), bytes(rng.getrandbits(8) for _ in range(37))]
    wheels = [
        (38000, _Q30, 4096),
        (5000, 1 << 29, 1 << 20),
        (200000, 3 << 29, 16),
        (35012, round(1.0123 * _Q30), 8192),
        (51234, round(0.9 * _Q30), 2000),
    ]
    return {
        "f32_to_ba64": [[w, f32_to_ba64(w)] for w in words],
        "sin_cos_q62": [[wrap_i64(a), *sin_cos_q62(a)] for a in angles],
        "crc32_mpeg2": [[d.hex(), crc32_mpeg2(d)] for d in crc_data],
        "quad_table": list(QUAD_TABLE),
        "unwrap16": [
            [p, n, unwrap16(p, n)]
            for p, n in (
                (0, 1),
                (1, 0),
                (65535, 0),
                (0, 65535),
                (100, 32867),
                (32867, 100),
                (40000, 7233),
                (7232, 40000),
            )
        ],
        "wheel_constant": [[d, k, c, *wheel_constant(d, k, c)] for d, k, c in wheels],
        "gyro_stream": _gyro_stream(rng),
    }


def _gyro_stream(rng: random.Random) -> dict[str, Any]:
    """A byte stream with garbage, false headers, a corrupted frame and a gap; the results."""

    def frame(seq: int, yaw: float, status: int = 0x77) -> bytes:
        yaw_word = int.from_bytes(_f32_bytes(yaw), "big")
        return encode_frame(
            GyroFrame((0x3A000000, 0xBA000000, yaw_word), (0, 0, 0x3F800000), status, seq, 41)
        )

    good = [frame(s, 1e-3 * (s - 5)) for s in range(12)]
    corrupt = bytearray(good[4])
    corrupt[10] ^= 0x40
    stream = (
        bytes(rng.getrandbits(8) for _ in range(17))
        + b"\xfe\x81\xff\x55\x01\x02"
        + good[0]
        + good[1]
        + bytes(corrupt)
        + good[5]
        + good[5]
        + b"\xfe\x81"
        + good[6]
        + frame(7, 0.0, status=0x73)
        + good[9]
        + good[10][:20]
        + good[11]
    )
    sink = _Collect()
    rx = GyroReceiver(sink)
    rx.feed_chunk(stream)
    return {"hex": stream.hex(), "accepted_ba64": sink.deltas, "counters": rx.counters.as_dict()}


class _Collect:
    """A gyro sink that keeps the accepted deltas (costs nothing)."""

    def __init__(self) -> None:
        self.deltas: list[int] = []

    def __call__(self, delta: int) -> int:
        self.deltas.append(delta)
        return 0


def _f32_bytes(value: float) -> bytes:
    return struct.pack(">f", value)


def generate(seed: int = 1) -> dict[str, Any]:
    """The whole vector document (deterministic for a seed)."""
    return {
        "format": FORMAT,
        "version": VERSION,
        "seed": seed,
        "q_formats": [asdict(f) for f in Q_FORMATS],
        "rounding": ROUNDING,
        "constants": constants(),
        "sin_table_q62": list(SIN_TABLE_Q62),
        "input_columns": list(INPUT_COLUMNS),
        "output_columns": list(OUTPUT_COLUMNS),
        "units": _unit_vectors(seed),
        "cases": [_case(*spec, seed=seed + i) for i, spec in enumerate(_CASES)],
    }


def write(doc: Mapping[str, Any], path: str | Path) -> None:
    """Write the document as compact JSON (one case row per line is not needed)."""
    write_atomic(path, json.dumps(doc, separators=(",", ":")) + "\n")


def read(path: str | Path) -> dict[str, Any]:
    """Read a vector document.

    Raises:
        VectorFormatError: not JSON, or not this format and version.
    """
    try:
        doc = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise VectorFormatError(f"{path}: cannot read vectors: {err}") from err
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise VectorFormatError(f"{path}: not an {FORMAT} file")
    if doc.get("version") != VERSION:
        raise VectorFormatError(f"{path}: version {doc.get('version')!r}, expected {VERSION}")
    return doc


def check(doc: Mapping[str, Any]) -> int:
    """Re-run every vector of ``doc`` against this core; the number of values checked.

    Raises:
        VectorMismatchError: the first value that differs, with where it is.
        VectorFormatError: a case or unit table is malformed.
    """
    checked = 0
    try:
        units = doc["units"]
        for word, expect in units["f32_to_ba64"]:
            _expect(f32_to_ba64(word), expect, f"f32_to_ba64(0x{word:08X})")
        for angle, s, c in units["sin_cos_q62"]:
            _expect(list(sin_cos_q62(angle)), [s, c], f"sin_cos_q62({angle})")
        for data, crc in units["crc32_mpeg2"]:
            _expect(crc32_mpeg2(bytes.fromhex(data)), crc, f"crc32_mpeg2({data[:16]}...)")
        _expect(list(QUAD_TABLE), units["quad_table"], "quad_table")
        for prev, now, delta in units["unwrap16"]:
            _expect(unwrap16(prev, now), delta, f"unwrap16({prev}, {now})")
        for d, k, c, mant, shift in units["wheel_constant"]:
            _expect(list(wheel_constant(d, k, c)), [mant, shift], f"wheel_constant({d},{k},{c})")
        stream = units["gyro_stream"]
        sink = _Collect()
        rx = GyroReceiver(sink)
        for byte in bytes.fromhex(stream["hex"]):
            rx.feed_byte(byte)
        _expect(sink.deltas, stream["accepted_ba64"], "gyro_stream accepted")
        _expect(rx.counters.as_dict(), stream["counters"], "gyro_stream counters")
        checked += sum(len(units[k]) for k in ("f32_to_ba64", "sin_cos_q62", "unwrap16"))
        for case in doc["cases"]:
            checked += _check_case(case)
    except (KeyError, TypeError, ValueError) as err:
        if isinstance(err, VectorMismatchError):
            raise
        raise VectorFormatError(f"malformed vector document: {err!r}") from err
    return checked


def _expect(got: object, expect: object, where: str) -> None:
    if got != expect:
        raise VectorMismatchError(f"{where}: expected {expect!r}, got {got!r}")


def _check_case(case: Mapping[str, Any]) -> int:
    config = OdometryConfig.from_raw(case["params"])
    _expect(derive(config).as_dict(), case["derived"], f"{case['name']}: derived constants")
    cx0, cy0 = case["counts0"]
    core = FixedOdometry(config, (cx0, cy0))
    events = {k: (x, y, h) for k, x, y, h in case["set_pose"]}
    if len(case["inputs"]) != len(case["outputs"]):
        raise VectorFormatError(f"{case['name']}: inputs and outputs differ in length")
    for k, ((cx, cy, words), expect) in enumerate(
        zip(case["inputs"], case["outputs"], strict=True)
    ):
        if k in events:
            core.set_pose(*events[k])
        for w in words:
            core.add_gyro_word(w)
        core.step(cx, cy)
        got = _outputs(core)
        core.clear_latched()
        if got != expect:
            col = next(i for i, (a, b) in enumerate(zip(got, expect, strict=True)) if a != b)
            raise VectorMismatchError(
                f"{case['name']} step {k}: {OUTPUT_COLUMNS[col]} expected {expect[col]}, "
                f"got {got[col]}"
            )
    return len(case["outputs"]) * len(OUTPUT_COLUMNS)
