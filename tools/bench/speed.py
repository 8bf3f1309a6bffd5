"""``opws bench``: speed, latency, memory and start-up figures, each with its goal.

Every figure is a rate or a ratio taken in this run: real-time factors are simulated time over
wall time, decoding is a rate over pymavlink's rate on an equal workload, and the repeats of
the figures that share the CPU are interleaved (reference, fast, 1 ms rig, world, then again)
so that a change in the machine's load hits them all alike. The best repeat is kept; the spread
is printed.

Figures (the keys of ``--json``):

- ``rtf_reference``, ``rtf_fast``: ``opws simulate --scenario full-rate`` (files written) with
  the scalar reference kernel and with the fast path;
- ``rtf_fast_1ms``: the rig in 1 ms windows (the pacing of ``opws serve``), full-rate motion;
- ``rtf_world``: the world alone on the same scenario (the limit of the rest);
- ``decode_vs_pymavlink_incremental``, ``decode_vs_pymavlink_bulk``: pose frames per second of
  the stream and bulk decoders over pymavlink's LOCAL_POSITION_NED parse rate (``[bench]``
  extra; null when pymavlink is missing), each rate on the CPU time of whole runs over at
  least half a second (decoding is single-threaded: on a busy machine the wall time of the
  bulk decoder's 0.1 s run swung its ratio from 8x to 19x while pymavlink's 2.5 s runs
  averaged the load out);
- ``latency_p50_ms``, ``latency_p99_ms``: the device's last byte to the host callback over a
  pty at 1 kHz;
- ``rss_sim_mb``, ``rss_host_mb``: peak RSS of a free-running simulation (one hour) and of a
  host reading 3.6 million poses;
- ``import_host_ms``: ``import host`` in a fresh interpreter.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
import tty
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from protocol.atomic import write_atomic

#: JSON keys, in order (the contract of ``opws bench --json``).
KEYS = (
    "rtf_reference",
    "rtf_fast",
    "rtf_fast_1ms",
    "rtf_world",
    "decode_vs_pymavlink_incremental",
    "decode_vs_pymavlink_bulk",
    "latency_p50_ms",
    "latency_p99_ms",
    "rss_sim_mb",
    "rss_host_mb",
    "import_host_ms",
)

#: Goals on a 2-core machine: (figure, comparison, value).
GOALS: dict[str, tuple[str, float]] = {
    "rtf_fast": (">=", 20.0),
    "rtf_fast_1ms": (">=", 8.0),
    "decode_vs_pymavlink_incremental": (">=", 2.5),
    "decode_vs_pymavlink_bulk": (">=", 15.0),
    "latency_p99_ms": ("<=", 1.0),
    "import_host_ms": ("<", 100.0),
}

HZ = 168_000_000


@dataclass(frozen=True)
class Options:
    """How much to measure.

    Attributes:
        repeats: interleaved repeats of the CPU figures.
        sim_s: simulated seconds of each ``opws simulate`` run (None: the whole scenario).
        rig_s: simulated seconds of full-rate motion in 1 ms windows.
        latency_s: seconds of the 1 kHz latency link.
        memory_minutes: simulated minutes of the long free run (the one-minute run is always
            measured beside it for the flatness ratio).
        host_poses: poses the host reads for its peak memory.
        decode_frames: frames per decoding run.
    """

    repeats: int = 3
    sim_s: float | None = None
    rig_s: float = 4.0
    latency_s: float = 5.0
    memory_minutes: float = 60.0
    host_poses: int = 3_600_000
    decode_frames: int = 200_000

    @classmethod
    def quick(cls) -> Options:
        return cls(
            repeats=2,
            sim_s=5.0,
            rig_s=1.0,
            latency_s=2.0,
            memory_minutes=2.0,
            host_poses=360_000,
            decode_frames=50_000,
        )


#: A real-time factor: (simulated s / wall s, simulated s / CPU s of this process and of the
#: children it waited for meanwhile: the world's process of ``opws simulate``).
Rtf = tuple[float, float]


def _cpu_s() -> float:
    """CPU seconds of this process and of its children that ended (and were waited for)."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def _rtf(sim_s: float, wall0: float, cpu0: float) -> Rtf:
    return sim_s / (time.perf_counter() - wall0), sim_s / (_cpu_s() - cpu0)


def _rtf_simulate(engine: str, sim_s: float | None) -> Rtf:
    from firmware_model.rig import BoardSetup, simulate

    setup = BoardSetup("full-rate", "paper", 1)
    with tempfile.TemporaryDirectory() as tmp:
        t0, c0 = time.perf_counter(), _cpu_s()
        summary = simulate(setup, duration_s=sim_s, out_dir=tmp, engine=engine)
        return _rtf(float(summary["sim_seconds"]), t0, c0)


def _rtf_rig_1ms(rig_s: float) -> Rtf:
    from firmware_model.rig import Rig

    rig = Rig("full-rate", "paper", 1, window_s=0.001)
    rig.advance(3 * HZ)  # past the start-up bias estimation: in motion
    end = rig.now + int(rig_s * HZ)
    step = HZ // 1000
    t0, c0 = time.perf_counter(), _cpu_s()
    while rig.now < end:
        rig.advance(rig.now + step)
    return _rtf(rig_s, t0, c0)


def _rtf_world(sim_s: float | None) -> Rtf:
    from firmware_model.world import World

    world = World("full-rate", "paper", 1)
    end = world.end_cycle if sim_s is None else int(sim_s * HZ)
    step = HZ // 100
    t0, c0 = time.perf_counter(), _cpu_s()
    c = 0
    while c < end:
        c = min(end, c + step)
        world.advance(c)
    return _rtf(end / HZ, t0, c0)


#: CPU seconds each decoding rate is measured over at least (whole runs).
_DECODE_MIN_CPU_S = 0.5


def _decode_rates(frames: int) -> Callable[[], tuple[float, float, float]] | None:
    """A run of (pymavlink, incremental, bulk) frames/s on captures of ``frames`` frames, or
    None when pymavlink is not installed."""
    try:
        from pymavlink.dialects.v20 import common as mavlink
    except ImportError:
        return None
    from protocol import StreamDecoder, encode
    from protocol.bulk import decode_capture

    ours = b"".join(
        encode(
            "pose",
            {
                "pose_seq": k,
                "t_us": 1000 * k,
                "status": 2,
                "x_m": 1e-4 * k,
                "y_m": -2e-4 * k,
                "heading_rad": 1e-3 * k,
            },
            seq=k & 0xFF,
        )
        for k in range(frames)
    )
    sender = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    mav = b"".join(
        mavlink.MAVLink_local_position_ned_message(k, 1e-4 * k, -2e-4 * k, 0.5, 0.1, 0.2, 0.3).pack(
            sender
        )
        for k in range(frames)
    )
    chunk = 4096  # reads as from a serial port

    def rate(run: Callable[[], int]) -> float:
        # CPU time of this (single-threaded) process over at least _DECODE_MIN_CPU_S: a
        # decoder that takes 0.1 s (bulk) and one that takes 2.5 s (pymavlink) are hit alike
        # by a busy machine, which wall time of one short run is not (a lost time slice
        # is a third of a 20 ms run and nothing of a 2 s one).
        n = 0
        c0 = time.process_time()
        while True:
            got = run()
            if got != frames:
                raise RuntimeError(f"decoded {got} frames of {frames}")
            n += got
            cpu = time.process_time() - c0
            if cpu >= _DECODE_MIN_CPU_S:
                return n / cpu

    def incremental() -> int:
        dec = StreamDecoder()
        return sum(len(dec.feed(ours[i : i + chunk])) for i in range(0, len(ours), chunk))

    def bulk() -> int:
        return len(decode_capture(ours).offsets)

    def pymav() -> int:
        parser = mavlink.MAVLink(None)
        n = 0
        for i in range(0, len(mav), chunk):
            got = parser.parse_buffer(mav[i : i + chunk])
            n += len(got) if got else 0
        return n

    return lambda: (rate(pymav), rate(incremental), rate(bulk))


#: A part of the bench in a fresh interpreter (:mod:`tools.bench._children`).
_CHILD = (sys.executable, "-m", "tools.bench._children")


def _env() -> dict[str, str]:
    """The environment of a child: this checkout first on its path."""
    root = str(Path(__file__).resolve().parents[2])
    return {**os.environ, "PYTHONPATH": root + os.pathsep + os.environ.get("PYTHONPATH", "")}


def _child(*args: str) -> dict[str, Any]:
    out = subprocess.run([*_CHILD, *args], check=True, capture_output=True, text=True, env=_env())
    doc: dict[str, Any] = json.loads(out.stdout)
    return doc


def _latency(seconds: float) -> tuple[float, float, int]:
    """p50 and p99 in ms of the device's last byte to the host's pose callback over a pty."""
    import numpy as np

    import host

    master, slave = os.openpty()
    tty.setraw(slave)
    path = os.ttyname(slave)
    latencies: list[int] = []

    def on_pose(pose: host.Pose) -> None:
        now_us = time.monotonic_ns() // 1000
        latencies.append((now_us - pose.t_device_us) % (1 << 32))

    child = subprocess.Popen(
        [*_CHILD, "latency_device", str(master), str(seconds)], pass_fds=(master,), env=_env()
    )
    try:
        with host.Device(path, handshake=False) as dev:
            dev.add_callback(on_pose)
            child.wait(timeout=seconds + 60)
            time.sleep(0.05)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
        os.close(master)
        os.close(slave)
    lat = np.array(latencies[10:], dtype=np.float64) * 1e-3  # skip the start-up
    if lat.size == 0:
        raise RuntimeError("no pose reached the host over the pty")
    return float(np.percentile(lat, 50)), float(np.percentile(lat, 99)), int(lat.size)


def _write_pose_capture(path: str, n: int) -> None:
    """A raw capture of ``n`` pose frames (built with numpy: header, payload, CRC-32)."""
    import numpy as np

    from protocol.bulk import _crc32_columns
    from protocol.framing import encode

    k = np.arange(n, dtype=np.int64)
    template = np.frombuffer(
        encode(
            "pose", {"pose_seq": 0, "t_us": 0, "status": 2, "x_m": 0, "y_m": 0, "heading_rad": 0}
        ),
        np.uint8,
    )
    size = template.size
    rows = np.tile(template, (n, 1))
    rows[:, 5] = (k & 0xFF).astype(np.uint8)  # sequence byte
    payload = np.zeros(n, np.dtype([("s", "<u4"), ("t", "<u4"), ("st", "<u2"), ("xyz", "<i4", 3)]))
    payload["s"] = k & 0xFFFFFFFF
    payload["t"] = (1000 * k) & 0xFFFFFFFF
    payload["st"] = 2
    payload["xyz"][:, 0] = (k % 1_000_000).astype(np.int32)
    rows[:, 6 : size - 4] = payload.view(np.uint8).reshape(n, -1)
    crc = _crc32_columns(np.ascontiguousarray(rows[:, : size - 4].T))
    rows[:, size - 4 :] = crc.astype("<u4").view(np.uint8).reshape(n, 4)
    write_atomic(path, rows.tobytes())


def _import_ms(repeats: int) -> tuple[float, float]:
    """Best ``import host`` and ``opws --version`` times (ms), interleaved."""
    host_ms: list[float] = []
    version_ms: list[float] = []
    for _ in range(max(3, repeats)):
        host_ms.append(_child("import_host")["ms"])
        t0 = time.perf_counter()
        subprocess.run(
            [sys.executable, "-m", "tools.cli", "--version"], check=True, capture_output=True
        )
        cli = time.perf_counter() - t0
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", "pass"], check=True, capture_output=True)
        bare = time.perf_counter() - t0
        version_ms.append(1000 * max(0.0, cli - bare))
    return min(host_ms), min(version_ms)


def measure(opts: Options, say: Callable[[str], None] = print) -> dict[str, Any]:
    """Every figure of :data:`KEYS` (None where it cannot be measured), plus notes."""
    figures: dict[str, Any] = dict.fromkeys(KEYS)
    spread: dict[str, list[float]] = {k: [] for k in KEYS[:4]}
    cpu: dict[str, list[float]] = {k: [] for k in KEYS[:4]}
    decode = _decode_rates(opts.decode_frames)
    dec_runs: list[tuple[float, float, float]] = []
    from protocol._native import build_name

    say(f"build: {build_name()} (opws --version; OPWS_PURE_PYTHON=1 runs the .py sources)")
    say(f"speed: {opts.repeats} interleaved repeats (reference, fast, fast 1 ms, world, decode)")
    for rep in range(opts.repeats):
        for key, rtf in (
            ("rtf_reference", _rtf_simulate("reference", opts.sim_s)),
            ("rtf_fast", _rtf_simulate("fast", opts.sim_s)),
            ("rtf_fast_1ms", _rtf_rig_1ms(opts.rig_s)),
            ("rtf_world", _rtf_world(opts.sim_s)),
        ):
            spread[key].append(rtf[0])
            cpu[key].append(rtf[1])
        if decode is not None:
            dec_runs.append(decode())
        say(
            f"  repeat {rep + 1}: "
            + ", ".join(f"{k} {v[-1]:.2f}" for k, v in spread.items())
            + (
                f", decode x{dec_runs[-1][1] / dec_runs[-1][0]:.2f} / x"
                f"{dec_runs[-1][2] / dec_runs[-1][0]:.1f}"
                if dec_runs
                else ""
            )
        )
    for key, values in spread.items():
        figures[key] = round(max(values), 2)
    notes: dict[str, Any] = {
        "spread": {k: [round(v, 2) for v in vs] for k, vs in spread.items()},
        # The same runs against CPU time (the world's process included): what the code does
        # on a core of its own (a busy machine lowers the wall-clock figures, much less these).
        "rtf_cpu": {k: round(max(vs), 2) for k, vs in cpu.items()},
    }
    if dec_runs:
        mav = max(r[0] for r in dec_runs)
        figures["decode_vs_pymavlink_incremental"] = round(max(r[1] for r in dec_runs) / mav, 2)
        figures["decode_vs_pymavlink_bulk"] = round(max(r[2] for r in dec_runs) / mav, 2)
        notes["pymavlink_frames_per_s"] = round(mav)
    else:
        notes["pymavlink"] = "missing: pip install 'opws[bench]' for the decoding figures"
        say("  decoding: pymavlink is not installed (pip install 'opws[bench]'): skipped")
    say(f"latency: {opts.latency_s:g} s of 1 kHz poses over a pty")
    p50, p99, n = _latency(opts.latency_s)
    figures["latency_p50_ms"], figures["latency_p99_ms"] = round(p50, 3), round(p99, 3)
    notes["latency_samples"] = n
    notes["build"] = build_name()
    say(f"memory: free-running simulation, 1 min and {opts.memory_minutes:g} min (subprocesses)")
    base_minutes = min(1.0, opts.memory_minutes)
    short = _child("sim_memory", str(base_minutes))
    long = _child("sim_memory", str(opts.memory_minutes)) if opts.memory_minutes > 1 else short
    figures["rss_sim_mb"] = round(long["peak_mb"], 1)
    notes["rss_sim_1min_mb"] = round(short["peak_mb"], 1)
    notes["rss_sim_base_minutes"] = base_minutes
    notes["rss_sim_minutes"] = opts.memory_minutes
    notes["rss_sim_ratio"] = round(long["peak_mb"] / short["peak_mb"], 3)
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "poses.bin")
        say(f"memory: a host reading {opts.host_poses:,} poses (file replay)")
        _write_pose_capture(path, opts.host_poses)
        host_run = _child("host_memory", path)
    if host_run["poses"] + host_run["dropped"] != opts.host_poses:
        raise RuntimeError(f"the host read {host_run['poses']} poses of {opts.host_poses}")
    notes["host_poses_dropped_by_slow_consumer"] = host_run["dropped"]
    figures["rss_host_mb"] = round(host_run["peak_mb"], 1)
    notes["rss_host_poses"] = opts.host_poses
    notes["host_poses_per_s"] = round(host_run["poses"] / host_run["wall_s"])
    host_ms, version_ms = _import_ms(opts.repeats)
    figures["import_host_ms"] = round(host_ms, 1)
    notes["opws_version_ms"] = round(version_ms, 1)
    return {"figures": figures, "notes": notes}


def verdicts(figures: dict[str, Any], notes: dict[str, Any]) -> list[tuple[str, str, bool]]:
    """(figure, goal text, met) for every goal with a figure."""
    out: list[tuple[str, str, bool]] = []
    for key, (op, goal) in GOALS.items():
        value = figures.get(key)
        if value is None:
            continue
        met = value >= goal if op == ">=" else value <= goal if op == "<=" else value < goal
        out.append((key, f"{op} {goal:g}", met))
    ratio = notes.get("rss_sim_ratio")
    if ratio is not None:
        out.append(("rss_sim_ratio", "<= 1.1 (peak over the 1-minute run's)", ratio <= 1.1))
    return out


def report(result: dict[str, Any], say: Callable[[str], None] = print) -> None:
    figures, notes = result["figures"], result["notes"]
    say("")
    for key in KEYS:
        value = figures[key]
        say(f"  {key:<34}{'n/a' if value is None else value}")
    say(f"  {'opws --version (ms over python -c pass)':<34}{notes['opws_version_ms']}")
    say(f"  {'build':<34}{notes.get('build', 'n/a')}")
    say(
        f"  memory: one-minute run {notes['rss_sim_1min_mb']} MB, "
        f"{notes['rss_sim_minutes']:g}-minute run / one-minute = {notes['rss_sim_ratio']}"
    )
    spreads = ", ".join(f"{k} {min(v)}..{max(v)}" for k, v in notes["spread"].items())
    say(f"  spread of the repeats: {spreads}")
    cpu = ", ".join(f"{k} {v}" for k, v in notes["rtf_cpu"].items())
    say(f"  real-time factors on CPU time (simulated s / CPU s, world's process included): {cpu}")
    if "pymavlink" in notes:
        say(f"  decoding: {notes['pymavlink']}")
    for key, goal, met in verdicts(figures, notes):
        say(f"  goal {key} {goal}: {'met' if met else 'NOT MET'}")
    load = os.getloadavg()[0]
    say(f"  (1-minute load average at the end: {load:.1f} on {os.cpu_count()} cores)")
