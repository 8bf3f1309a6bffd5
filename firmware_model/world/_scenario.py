"""Scenarios: the motion of the robot centre O_C, as data, planned into an exact time profile.

A scenario is a list of segments (lines, arcs, spins, pauses) driven with trapezoidal speed
profiles (acceleration-limited, cruise speed capped); the base is taken to follow the planned
profile exactly, so the true path has exactly the scenario's geometry. Headings change linearly
with the distance along a translational segment (the paper's formula (9)).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import numpy.typing as npt

from firmware_model.world._errors import WorldConfigError
from firmware_model.world._hardware import HARDWARE_SPEC, Hardware
from firmware_model.world._loader import builtin_names, read_document
from firmware_model.world._schema import REQUIRED, Choice, Num, Pair, Table, Tagged, Text, validate

_PKG = "firmware_model.world.scenarios"
F64 = npt.NDArray[np.float64]

_MOVE_COMMON: dict[str, Any] = {
    "heading_deg": Num(-36000.0, 36000.0, None, "deg", doc="heading at the end (absolute)"),
    "speed_mps": Num(0.01, 5.0, None, "m/s", doc="cruise speed (default: scenario's)"),
    "accel_mps2": Num(0.05, 20.0, None, "m/s^2", doc="acceleration limit (default: scenario's)"),
    "stop": Choice((True, False), True, doc="come to rest at the end (false: blend into next)"),
}

SEGMENT_SPEC = Tagged(
    "type",
    {
        "line": Table(
            {
                "to_m": Pair(-1000.0, 1000.0, None, "m", doc="end point (x, y), scenario frame"),
                "by_m": Pair(-1000.0, 1000.0, None, "m", doc="or: displacement (dx, dy)"),
                **_MOVE_COMMON,
            }
        ),
        "arc": Table(
            {
                "radius_m": Num(0.01, 1000.0, REQUIRED, "m", doc="arc radius"),
                "sweep_deg": Num(-3600.0, 3600.0, REQUIRED, "deg", doc="turn, + = left (CCW)"),
                **_MOVE_COMMON,
            }
        ),
        "spin": Table(
            {
                "angle_deg": Num(-36000.0, 36000.0, REQUIRED, "deg", doc="rotation in place"),
                "omega_dps": Num(1.0, 1000.0, None, "deg/s", doc="max turn rate"),
                "alpha_dps2": Num(1.0, 10000.0, None, "deg/s^2", doc="max angular accel"),
            }
        ),
        "pause": Table({"duration_s": Num(0.0, 3600.0, REQUIRED, "s", doc="stand still")}),
    },
    doc="the motion, in order",
)

SCENARIO_SPEC = Table(
    {
        "name": Text(doc="scenario name"),
        "description": Text(doc="one line for 'opws scenarios'"),
        "external": Choice(
            (True, False), False, doc="idle: no segments, the base waits for commands"
        ),
        "settle_s": Num(0.0, 600.0, 2.5, "s", doc="still time before the first segment"),
        "tail_s": Num(0.0, 3600.0, 1.0, "s", doc="still time after the last segment"),
        "start": Table(
            {
                "x_m": Num(-1000.0, 1000.0, 0.0, "m", doc="start of O_C, scenario frame"),
                "y_m": Num(-1000.0, 1000.0, 0.0, "m"),
                "heading_deg": Num(-360.0, 360.0, 0.0, "deg"),
            }
        ),
        "speed_mps": Num(0.01, 5.0, REQUIRED, "m/s", doc="default cruise speed"),
        "accel_mps2": Num(0.05, 20.0, REQUIRED, "m/s^2", doc="default acceleration limit"),
        "omega_dps": Num(1.0, 1000.0, 90.0, "deg/s", doc="default spin rate"),
        "alpha_dps2": Num(1.0, 10000.0, 180.0, "deg/s^2", doc="default spin acceleration"),
        "hardware": Table(
            {k: replace(v, default=None) for k, v in HARDWARE_SPEC.fields.items()},
            doc="hardware overrides (e.g. counts per rev)",
        ),
        "segments": SEGMENT_SPEC,
    }
)

#: Tangent mismatch (deg) still accepted where a segment blends into the next (stop = false).
BLEND_TOLERANCE_DEG = 0.5


@dataclass(frozen=True)
class Piece:
    """One planned segment: geometry plus a trapezoidal profile of its progress ``s``.

    Progress ``s`` is metres along a translational segment, radians of a spin. The profile
    accelerates from ``v_in`` to ``v_peak`` at ``accel``, cruises, and decelerates to
    ``v_out``.
    """

    kind: str  # line | arc | spin | pause
    t0_s: float
    duration_s: float
    length: float
    v_in: float
    v_peak: float
    v_out: float
    accel: float
    x0_m: float
    y0_m: float
    heading0_rad: float
    heading1_rad: float
    dir_rad: float  # line direction / arc start tangent
    radius_m: float  # arc radius, 0 otherwise
    sign: float  # arc turn sign / spin sign

    @property
    def t_accel_s(self) -> float:
        return (self.v_peak - self.v_in) / self.accel if self.accel > 0 else 0.0

    @property
    def t_decel_s(self) -> float:
        return (self.v_peak - self.v_out) / self.accel if self.accel > 0 else 0.0


@dataclass(frozen=True)
class Scenario:
    """A validated, planned scenario.

    Attributes:
        name, description: from the file.
        external: True for an idle scenario that waits for commands.
        settle_s, tail_s: still time before and after the motion.
        start: (x_m, y_m, heading_rad) of O_C at t = 0, scenario frame.
        pieces: the planned segments, in time order (the settle pause excluded).
        hardware: hardware overrides the scenario needs (validated field names).
    """

    name: str
    description: str
    external: bool
    settle_s: float
    tail_s: float
    start: tuple[float, float, float]
    pieces: tuple[Piece, ...]
    hardware: dict[str, Any]

    @property
    def motion_end_s(self) -> float:
        """Time at which the last segment ends (s)."""
        return self.settle_s + sum(p.duration_s for p in self.pieces)

    @property
    def duration_s(self) -> float:
        """Natural run length: settle + motion + tail (s)."""
        return self.motion_end_s + self.tail_s

    def path_length_m(self) -> float:
        """Total translational path length (m)."""
        return sum(p.length for p in self.pieces if p.kind in ("line", "arc"))

    def poses(self, t_s: F64) -> tuple[F64, F64, F64]:
        """Pose (x_m, y_m, heading_rad) of O_C at scenario times ``t_s``, scenario frame."""
        return _evaluate(self, np.asarray(t_s, dtype=np.float64))


def _trapezoid(length: float, v_in: float, v_out: float, v_max: float, a: float) -> float:
    """Peak speed of an acceleration-limited profile over ``length``."""
    return min(v_max, math.sqrt(max(0.0, (2.0 * a * length + v_in**2 + v_out**2) / 2.0)))


def _duration(length: float, v_in: float, v_peak: float, v_out: float, a: float) -> float:
    if length <= 0.0:
        return 0.0
    d_a = (v_peak**2 - v_in**2) / (2.0 * a)
    d_d = (v_peak**2 - v_out**2) / (2.0 * a)
    d_c = max(0.0, length - d_a - d_d)
    return (v_peak - v_in) / a + (v_peak - v_out) / a + d_c / v_peak


def _angle_diff_deg(a: float, b: float) -> float:
    return abs((math.degrees(a - b) + 180.0) % 360.0 - 180.0)


def _plan(d: dict[str, Any], source: str, hw: Hardware) -> tuple[Piece, ...]:
    """Turn validated segments into timed pieces (forward/backward speed passes)."""
    x, y = d["start"]["x_m"], d["start"]["y_m"]
    heading = math.radians(d["start"]["heading_deg"])
    tangent = heading
    raw: list[dict[str, Any]] = []
    for i, seg in enumerate(d["segments"]):
        where = f"{source}: segments[{i}]"
        kind = seg["type"]
        item: dict[str, Any] = {"kind": kind, "x0": x, "y0": y, "h0": heading, "where": where}
        if kind in ("line", "arc"):
            speed = seg["speed_mps"] if seg["speed_mps"] is not None else d["speed_mps"]
            accel = seg["accel_mps2"] if seg["accel_mps2"] is not None else d["accel_mps2"]
            if speed > hw.max_speed_mps:
                raise WorldConfigError(
                    f"{where}.speed_mps: expected 0.01..{hw.max_speed_mps:g} m/s "
                    f"(hardware max_speed_mps), got {speed:g}"
                )
            if accel > hw.max_accel_mps2:
                raise WorldConfigError(
                    f"{where}.accel_mps2: expected 0.05..{hw.max_accel_mps2:g} m/s^2 "
                    f"(hardware max_accel_mps2), got {accel:g}"
                )
            h1 = math.radians(seg["heading_deg"]) if seg["heading_deg"] is not None else heading
            item.update(speed=speed, accel=accel, h1=h1, stop=seg["stop"])
            if kind == "line":
                has_to, has_by = seg["to_m"] is not None, seg["by_m"] is not None
                if has_to == has_by:
                    raise WorldConfigError(
                        f"{where}: give exactly one of to_m = [x, y] or by_m = [dx, dy] (m)"
                    )
                tx, ty = seg["to_m"] if has_to else (x + seg["by_m"][0], y + seg["by_m"][1])
                length = math.hypot(tx - x, ty - y)
                if length < 1e-6:
                    raise WorldConfigError(f"{where}: expected a line of at least 1e-6 m")
                direction = math.atan2(ty - y, tx - x)
                item.update(length=length, dir=direction, radius=0.0, sign=1.0, t_in=direction)
                x, y, tangent = tx, ty, direction
                item["t_out"] = direction
            else:
                radius, sweep = seg["radius_m"], math.radians(seg["sweep_deg"])
                if sweep == 0.0:
                    raise WorldConfigError(f"{where}.sweep_deg: expected a non-zero turn")
                if speed**2 / radius > accel:
                    raise WorldConfigError(
                        f"{where}.speed_mps: at most sqrt(accel * radius) = "
                        f"{math.sqrt(accel * radius):.3g} m/s on this arc, got {speed:g}"
                    )
                sign = 1.0 if sweep > 0 else -1.0
                cx = x - sign * radius * math.sin(tangent)
                cy = y + sign * radius * math.cos(tangent)
                item.update(
                    length=radius * abs(sweep), dir=tangent, radius=radius, sign=sign, t_in=tangent
                )
                ang = sweep
                px, py = item["x0"] - cx, item["y0"] - cy
                x = cx + px * math.cos(ang) - py * math.sin(ang)
                y = cy + px * math.sin(ang) + py * math.cos(ang)
                tangent = tangent + sweep
                item["t_out"] = tangent
            omega = abs(h1 - heading) / item["length"] * speed
            if omega > hw.max_omega_radps:
                raise WorldConfigError(
                    f"{where}.heading_deg: turning {math.degrees(h1 - heading):g} deg over "
                    f"{item['length']:.3g} m at {speed:g} m/s needs {omega:.3g} rad/s, "
                    f"hardware max_omega_radps is {hw.max_omega_radps:g}"
                )
            heading = h1
        elif kind == "spin":
            omega = math.radians(
                seg["omega_dps"] if seg["omega_dps"] is not None else d["omega_dps"]
            )
            alpha = math.radians(
                seg["alpha_dps2"] if seg["alpha_dps2"] is not None else d["alpha_dps2"]
            )
            if omega > hw.max_omega_radps or alpha > hw.max_alpha_radps2:
                raise WorldConfigError(
                    f"{where}: spin rate/acceleration beyond the hardware limits "
                    f"({math.degrees(hw.max_omega_radps):.4g} deg/s, "
                    f"{math.degrees(hw.max_alpha_radps2):.4g} deg/s^2)"
                )
            angle = math.radians(seg["angle_deg"])
            item.update(
                length=abs(angle),
                speed=omega,
                accel=alpha,
                h1=heading + angle,
                stop=True,
                dir=0.0,
                radius=0.0,
                sign=1.0 if angle >= 0 else -1.0,
            )
            heading += angle
        else:
            item.update(
                length=0.0,
                speed=0.0,
                accel=0.0,
                h1=heading,
                stop=True,
                dir=0.0,
                radius=0.0,
                sign=1.0,
                duration=seg["duration_s"],
            )
        raw.append(item)

    # Junction speeds: 0 unless a translational segment blends into the next one.
    n = len(raw)
    v_join = [0.0] * (n + 1)
    for i in range(n - 1):
        a, b = raw[i], raw[i + 1]
        if a["kind"] in ("line", "arc") and not a["stop"]:
            if b["kind"] not in ("line", "arc"):
                raise WorldConfigError(
                    f"{a['where']}.stop: false needs a line or arc next, got {b['kind']}"
                )
            turn = _angle_diff_deg(a["t_out"], b["t_in"])
            if turn > BLEND_TOLERANCE_DEG:
                raise WorldConfigError(
                    f"{a['where']}.stop: false needs a tangent-continuous next segment "
                    f"(within {BLEND_TOLERANCE_DEG} deg), the path turns {turn:.3g} deg"
                )
            v_join[i + 1] = min(a["speed"], b["speed"])
    for i in range(n - 1, -1, -1):  # backward: be able to brake
        r = raw[i]
        if r["kind"] in ("line", "arc"):
            v_join[i] = min(v_join[i], math.sqrt(v_join[i + 1] ** 2 + 2 * r["accel"] * r["length"]))
    for i in range(n):  # forward: be able to accelerate
        r = raw[i]
        if r["kind"] in ("line", "arc"):
            v_join[i + 1] = min(
                v_join[i + 1], math.sqrt(v_join[i] ** 2 + 2 * r["accel"] * r["length"])
            )

    pieces: list[Piece] = []
    t = d["settle_s"]
    for i, r in enumerate(raw):
        v_in, v_out = v_join[i], v_join[i + 1]
        if r["kind"] == "pause":
            v_peak, dur = 0.0, float(r["duration"])
        elif r["length"] == 0.0:
            v_peak, dur = 0.0, 0.0
        else:
            v_peak = _trapezoid(r["length"], v_in, v_out, r["speed"], r["accel"])
            dur = _duration(r["length"], v_in, v_peak, v_out, r["accel"])
        pieces.append(
            Piece(
                kind=r["kind"],
                t0_s=t,
                duration_s=dur,
                length=r["length"],
                v_in=v_in,
                v_peak=v_peak,
                v_out=v_out,
                accel=r["accel"],
                x0_m=r["x0"],
                y0_m=r["y0"],
                heading0_rad=r["h0"],
                heading1_rad=r["h1"],
                dir_rad=r["dir"],
                radius_m=r["radius"],
                sign=r["sign"],
            )
        )
        t += dur
    return tuple(pieces)


def scenario_from_dict(
    data: dict[str, Any],
    source: str,
    speed_mps: float | None = None,
    hardware: Hardware | None = None,
) -> Scenario:
    """Validate and plan a parsed scenario table.

    Args:
        data: the parsed table.
        source: label for messages.
        speed_mps: if given, the cruise speed of every translational segment (m/s).
        hardware: the base hardware whose limits bound the plan (default: nominal + the
            scenario's own overrides).
    """
    d = validate(data, SCENARIO_SPEC, source)
    overrides = {k: v for k, v in d["hardware"].items() if v is not None}
    hw = (hardware or Hardware()).with_overrides(overrides, f"{source}: hardware")
    if speed_mps is not None:
        if not 0.01 <= speed_mps <= hw.max_speed_mps:
            raise WorldConfigError(
                f"{source}: speed: expected 0.01..{hw.max_speed_mps:g} m/s, got {speed_mps:g}"
            )
        d["speed_mps"] = speed_mps
        for seg in d["segments"]:
            if seg["type"] in ("line", "arc"):
                seg["speed_mps"] = speed_mps
    if d["external"] and d["segments"]:
        raise WorldConfigError(f"{source}: segments: expected none when external = true")
    pieces = _plan(d, source, hw)
    return Scenario(
        name=d["name"],
        description=d["description"],
        external=d["external"],
        settle_s=d["settle_s"],
        tail_s=d["tail_s"],
        start=(d["start"]["x_m"], d["start"]["y_m"], math.radians(d["start"]["heading_deg"])),
        pieces=pieces,
        hardware=overrides,
    )


def load_scenario(name_or_path: str, speed_mps: float | None = None) -> Scenario:
    """Load and plan a built-in scenario by name, or a ``.toml``/``.json`` file by path.

    Args:
        name_or_path: built-in name (see :func:`scenario_names`) or a file path.
        speed_mps: optional cruise speed for every line and arc (m/s).

    Raises:
        WorldConfigError: unknown name, bad syntax, a bad field, or an infeasible plan.
    """
    source, data = read_document("scenario", name_or_path, _PKG)
    return scenario_from_dict(data, source, speed_mps)


def scenario_names() -> list[str]:
    """Names of the built-in scenarios."""
    return builtin_names(_PKG)


def _progress(tau: F64, v_in: F64, v_peak: F64, v_out: F64, a: F64, length: F64) -> F64:
    """Progress along trapezoidal profiles at local times ``tau`` (vectorised)."""
    safe_a = np.where(a > 0, a, 1.0)
    t_a = np.where(a > 0, (v_peak - v_in) / safe_a, 0.0)
    t_d = np.where(a > 0, (v_peak - v_out) / safe_a, 0.0)
    d_a = np.where(a > 0, (v_peak**2 - v_in**2) / (2 * safe_a), 0.0)
    d_d = np.where(a > 0, (v_peak**2 - v_out**2) / (2 * safe_a), 0.0)
    d_c = np.maximum(length - d_a - d_d, 0.0)
    t_c = np.where(v_peak > 0, d_c / np.where(v_peak > 0, v_peak, 1.0), 0.0)
    s_acc = v_in * tau + 0.5 * a * tau**2
    s_cru = d_a + v_peak * (tau - t_a)
    u = tau - t_a - t_c
    s_dec = d_a + d_c + v_peak * u - 0.5 * a * u**2
    s = np.where(tau < t_a, s_acc, np.where(tau < t_a + t_c, s_cru, s_dec))
    s = np.where(tau >= t_a + t_c + t_d, length, s)
    return np.clip(s, 0.0, length)


_PIECE_COLUMNS = (
    "t0_s", "duration_s", "length", "v_in", "v_peak", "v_out", "accel", "x0_m", "y0_m",
    "heading0_rad", "heading1_rad", "dir_rad", "radius_m", "sign",
)  # fmt: skip
_KIND_CODE = {"line": 0, "arc": 1, "spin": 2, "pause": 3}


@functools.lru_cache(maxsize=64)
def _piece_table(pieces: tuple[Piece, ...]) -> dict[str, np.ndarray]:
    """Columns of the pieces as arrays (cached: evaluated every window)."""
    table = {n: np.array([getattr(q, n) for q in pieces], dtype=np.float64) for n in _PIECE_COLUMNS}
    table["kind"] = np.array([_KIND_CODE[q.kind] for q in pieces])
    return table


def _evaluate(sc: Scenario, t: F64) -> tuple[F64, F64, F64]:
    x0, y0, h0 = sc.start
    if not sc.pieces:
        return (np.full(t.shape, x0), np.full(t.shape, y0), np.full(t.shape, h0))
    table = _piece_table(sc.pieces)
    starts = table["t0_s"]
    idx = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(sc.pieces) - 1)

    def col(name: str) -> F64:
        return table[name][idx]

    kind = table["kind"][idx]
    dur, length = col("duration_s"), col("length")
    tau = np.clip(t - col("t0_s"), 0.0, dur)
    s = _progress(tau, col("v_in"), col("v_peak"), col("v_out"), col("accel"), length)
    before = t < starts[0]
    s = np.where(before, 0.0, s)
    frac = np.where(length > 0, s / np.where(length > 0, length, 1.0), 0.0)
    px, py = col("x0_m"), col("y0_m")
    h_0, h_1 = col("heading0_rad"), col("heading1_rad")
    heading = np.where(kind == 2, h_0 + col("sign") * s, h_0 + (h_1 - h_0) * frac)
    dirr = col("dir_rad")
    cd, sd = np.cos(dirr), np.sin(dirr)
    # line
    lx, ly = px + s * cd, py + s * sd
    # arc: centre to the left (sign +) or right of the start tangent
    r, sign = col("radius_m"), col("sign")
    cx, cy = px - sign * r * sd, py + sign * r * cd
    phi = sign * np.where(r > 0, s / np.where(r > 0, r, 1.0), 0.0)
    cp, sp, rx, ry = np.cos(phi), np.sin(phi), px - cx, py - cy
    ax = cx + rx * cp - ry * sp
    ay = cy + rx * sp + ry * cp
    x = np.where(kind == 0, lx, np.where(kind == 1, ax, px))
    y = np.where(kind == 0, ly, np.where(kind == 1, ay, py))
    heading = np.where(before, h0, heading)
    return x, y, heading
