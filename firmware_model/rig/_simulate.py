"""``opws simulate``: run a scenario on the rig as fast as it goes and write what happened.

Files written into the output directory:

- ``capture.bin`` (serial link): every byte USART2 transmitted, in order; ``opws decode`` reads it.
- ``capture.log`` (CAN link): every frame CAN1 transmitted, in the ``candump -L`` text format
  (``(t) can0 ID#DATA R``, t in s of simulated time), which python-can's ``LogReader`` and
  ``opws decode --can`` read. (``.log`` rather than ``.asc``: python-can's ASC writer stamps the
  wall-clock date into its header, which would make two identical runs differ.)
- ``truth.tum``: the true pose of the reported point (robot centre or odometer origin, as the
  board's ``pose_point`` says), one row per 100 us physics step, in the board's field frame:
  the world's truth moved by the inverse of the odometer's true pose at power-on, which is
  where the board's frame has its origin (PROTOCOL.md section 1), so both files compare directly
  (``evo_ape tum truth.tum estimate.tum``).
- ``estimate.tum``: every pose the board streamed, decoded from the capture with protocol's
  decoder (CAN: joined with ``protocol.PoseJoiner``), at its device time ``t_us``.
- ``stats.json``: the summary below plus the configuration, MCU statistics and firmware
  counters.

TUM rows are ``t x y z qx qy qz qw`` (s, m, unit quaternion of the heading about +Z).
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from firmware_model.rig._board_frame import POINTS, BoardFrame
from firmware_model.rig._output import RigOutput, Truth
from firmware_model.rig._rig import Rig
from firmware_model.rig._setup import BoardSetup
from firmware_model.rig._tum import tum_rows
from protocol.atomic import AtomicFile, OutputFolder
from protocol.bulk import decode_capture
from protocol.can import PoseJoiner
from protocol.catalogue import PARAMS_BY_NAME

I64 = npt.NDArray[np.int64]
F64 = npt.NDArray[np.float64]

SUMMARY_KEYS = (
    "sim_seconds",
    "wall_seconds",
    "cpu_load",
    "irq",
    "lost_edges",
    "uart_overruns",
    "gyro_frames_bad",
    "poses_sent",
    "final_error_mm",
    "path_length_mm",
)


#: The rig's window in ``opws simulate``: nothing outside the run waits on a window (host
#: requests split windows at their own times), and each window costs some fixed work in the
#: rig, the MCU and the files (10 ms windows spent about a sixth of the run on it), so windows
#: are long; the files are the same for any window (tested).
DEFAULT_WINDOW_S = 0.1

#: Engines of ``opws simulate``: the MCU's EXTI fast path, or its scalar reference kernel.
ENGINES = ("fast", "reference")

#: Truth kept for looking up the time of a pose: one second (a pose is decoded a few
#: milliseconds after its step, so this is ample).
_TRUTH_HELD_S = 1


#: Rows formatted per TUM write and serial bytes per decoding pass: numpy's cost per call
#: (about 0.3 ms) would dominate a 10 ms window's 100 truth rows and 10 poses, so both are
#: batched by size (bounded, so memory stays flat).
_TUM_BATCH_ROWS = 8192
_DECODE_BATCH_BYTES = 16384


class _TumWriter:
    """TUM rows collected and written in batches of about :data:`_TUM_BATCH_ROWS`."""

    def __init__(self, out: AtomicFile | None) -> None:
        self.out = out
        self._parts: list[tuple[F64, F64, F64, F64]] = []
        self._rows = 0

    def add(self, t_s: F64, x: F64, y: F64, h: F64) -> None:
        if self.out is None or not t_s.size:
            return
        self._parts.append((t_s, x, y, h))
        self._rows += t_s.size
        if self._rows >= _TUM_BATCH_ROWS:
            self.flush()

    def flush(self) -> None:
        if self.out is None or not self._parts:
            return
        parts, self._parts, self._rows = self._parts, [], 0
        if len(parts) == 1:
            cols = parts[0]
        else:
            cols = tuple(np.concatenate([p[i] for p in parts]) for i in range(4))  # type: ignore[assignment]
        self.out.write(tum_rows(*cols))


class _TruthTrack:
    """Truth of the reported point in the board frame: files, path length, lookup by cycle.

    Samples are held as the windows came (one chunk each) and dropped chunk by chunk, so a
    window costs its own samples only, never a copy of the whole second held.
    """

    def __init__(self, point: str, clock_hz: int, out: AtomicFile | None) -> None:
        self.frame = BoardFrame(point)
        self.clock_hz = clock_hz
        self.file = out
        self.out = _TumWriter(out)
        self.path_m = 0.0
        self._last: tuple[float, float] | None = None
        self._chunks: list[tuple[I64, F64, F64, F64]] = []
        self._lo = 0  # no sample before this cycle is held (as if cut at exactly one second)

    def add(self, t: Truth) -> None:
        if not len(t):
            return
        x, y, h = self.frame.move(t)
        if self._last is not None:
            first = math.hypot(float(x[0]) - self._last[0], float(y[0]) - self._last[1])
            # The same sum as over the steps with the previous sample prepended.
            steps = np.hypot(np.diff(x), np.diff(y))
            self.path_m += float(np.concatenate(([first], steps)).sum())
        else:
            self.path_m += float(np.hypot(np.diff(x), np.diff(y)).sum())
        self._last = (float(x[-1]), float(y[-1]))
        if t.tum is not None and self.file is not None:
            # Formatted in the world's process (the same rows): written in order.
            self.out.flush()
            self.file.write(t.tum.data)
        else:
            self.out.add(t.cycle / self.clock_hz, x, y, h)
        self._chunks.append((t.cycle, x, y, h))
        self._lo = int(t.cycle[-1]) - _TRUTH_HELD_S * self.clock_hz
        while len(self._chunks) > 1 and self._chunks[0][0][-1] < self._lo:
            self._chunks.pop(0)

    def _held(self, first_cycle: int) -> tuple[I64, F64, F64, F64]:
        """The held samples from the chunk before ``first_cycle`` on (one array each)."""
        chunks = self._chunks
        k = len(chunks) - 1
        while k > 0 and chunks[k][0][0] > first_cycle:
            k -= 1
        if k == len(chunks) - 1:
            return chunks[k]
        part = chunks[k:]
        return (
            np.concatenate([p[0] for p in part]),
            np.concatenate([p[1] for p in part]),
            np.concatenate([p[2] for p in part]),
            np.concatenate([p[3] for p in part]),
        )

    def lookup(self, cycles: I64) -> tuple[npt.NDArray[np.bool_], F64, F64, F64]:
        """Truth at each of ``cycles`` (linear between samples) and whether it is held."""
        n = cycles.size
        if not self._chunks or not n:
            z = np.zeros(n)
            return np.zeros(n, bool), z, z, z
        cyc, x, y, h = self._held(int(cycles.min()))
        lo = int(cyc[int(cyc.searchsorted(self._lo))]) if self._lo > cyc[0] else int(cyc[0])
        ok = (cycles >= lo) & (cycles <= cyc[-1])
        c = np.where(ok, cycles, cyc[-1])
        k = cyc.searchsorted(c, "right") - 1
        k1 = np.minimum(k + 1, cyc.size - 1)
        exact = (cyc[k] == c) | (k + 1 >= cyc.size)
        span = np.where(exact, 1, cyc[k1] - cyc[k])
        f = (c - cyc[k]) / span
        xs = np.where(exact, x[k], x[k] + f * (x[k1] - x[k]))
        ys = np.where(exact, y[k], y[k] + f * (y[k1] - y[k]))
        hs = np.where(exact, h[k], h[k] + f * (h[k1] - h[k]))
        return ok, xs, ys, hs

    def at(self, cycle: int) -> tuple[float, float, float] | None:
        """Truth at ``cycle`` (linear between samples), or None if not held."""
        ok, x, y, h = self.lookup(np.array([cycle], np.int64))
        return (float(x[0]), float(y[0]), float(h[0])) if ok[0] else None


class _Estimate:
    """Decoded poses: unwrapped sequence and time, the estimate file, errors against truth.

    Serial captures are decoded window by window with the bulk decoder (the bytes of a frame
    cut by the window end wait for the next one); CAN frames are joined with the joiner.
    """

    def __init__(self, link: str, base: int, cycles_per_us: int, out: AtomicFile | None) -> None:
        self.link = link
        self.cycles_per_us = cycles_per_us
        self.out = _TumWriter(out)
        self.joiner = PoseJoiner(base) if link == "can" else None
        self._held = bytearray()  # serial bytes not decoded yet
        self._held_since = 0  # rig cycle of the first of them
        self._decode_age = _TRUTH_HELD_S * cycles_per_us * 1_000_000 // 4
        self.count = 0
        self.lost = 0
        self.status_or = 0
        self._seq: int | None = None
        self._t: int | None = None
        self.last: tuple[int, float, float, float] | None = None
        self._pending: list[tuple[I64, F64, F64, F64]] = []
        self.max_error_m: float | None = None  # worst pose error against truth (memory flat)

    def _poses(
        self,
        seq: I64,
        seq_bits: int,
        t_raw: I64,
        t_bits: int,
        status: I64,
        x: F64,
        y: F64,
        h: F64,
    ) -> None:
        """Unwrap sequence and time of decoded poses (in stream order) and hold them."""
        n = seq.size
        if not n:
            return
        if self._seq is None:
            full_seq = seq[0] + _unwrap_steps(seq, seq_bits)
            full_t = t_raw[0] + _unwrap_steps(t_raw, t_bits)
            self.lost += int(full_seq[-1] - full_seq[0]) - (n - 1)
        else:
            prev_t = self._t or 0
            full_seq = self._seq + _unwrap_steps(np.concatenate(([self._seq], seq)), seq_bits)[1:]
            full_t = prev_t + _unwrap_steps(np.concatenate(([prev_t], t_raw)), t_bits)[1:]
            self.lost += int(full_seq[-1] - self._seq) - n
        self._seq, self._t = int(full_seq[-1]), int(full_t[-1])
        self.count += n
        self.status_or |= int(np.bitwise_or.reduce(status))
        self.last = (int(full_t[-1]), float(x[-1]), float(y[-1]), float(h[-1]))
        self._pending.append((full_t, x, y, h))

    def feed(self, out: RigOutput) -> None:
        if self.joiner is None:
            if not self._held:
                self._held_since = out.start_cycle
            self._held += out.serial_data
            # Decode in batches, but never hold bytes longer than the truth is held for.
            age = out.end_cycle - self._held_since
            if len(self._held) >= _DECODE_BATCH_BYTES or age >= self._decode_age:
                self._decode(final=False)
            return
        rows: list[tuple[int, int, int, float, float, float]] = []
        for _t, frame in out.can_frames:
            pose, _ = self.joiner.feed(frame.can_id, frame.data)
            if pose is not None:
                rows.append(
                    (pose.seq, pose.t_us, pose.status, pose.x_m, pose.y_m, pose.heading_rad)
                )
        if rows:
            cols = list(zip(*rows, strict=True))
            ints = [np.array(c, np.int64) for c in cols[:3]]
            floats = [np.array(c, np.float64) for c in cols[3:]]
            self._poses(ints[0], 8, ints[1], 24, ints[2], *floats)

    def _decode(self, final: bool) -> None:
        """Decode the held serial bytes; keep those of a frame still incomplete."""
        data = bytes(self._held)
        cap = decode_capture(data, final=final)
        self._held = bytearray(data[len(data) - cap.pending :] if cap.pending else b"")
        if "pose" not in cap.tables:
            return
        table = cap.tables["pose"][1]
        self._poses(
            table["pose_seq"].astype(np.int64),
            32,
            table["t_us"].astype(np.int64),
            32,
            table["status"].astype(np.int64),
            cap.column("pose", "x_m"),
            cap.column("pose", "y_m"),
            cap.column("pose", "heading_rad"),
        )

    def finish(self) -> None:
        """The end of the capture: decode what is held (a frame cut at the end is lost)."""
        if self._held:
            self._decode(final=True)

    def settle(self, truth: _TruthTrack, final: bool = False) -> None:
        """Write decoded poses and compare them with the truth once it is known."""
        if not self._pending:
            return
        parts = self._pending
        if len(parts) == 1:
            t_us, x, y, h = parts[0]
        else:
            t_us, x, y, h = (np.concatenate([p[i] for p in parts]) for i in range(4))
        ok, rx, ry, _rh = truth.lookup(t_us * self.cycles_per_us)
        done = t_us.size if final or ok.all() else int(np.argmin(ok))
        if done:
            sel = ok[:done]
            if sel.any():
                err = np.hypot(x[:done][sel] - rx[:done][sel], y[:done][sel] - ry[:done][sel])
                worst = float(err.max())
                if self.max_error_m is None or worst > self.max_error_m:
                    self.max_error_m = worst
            t_s = t_us[:done].astype(np.float64) * 1e-6
            self.out.add(t_s, x[:done], y[:done], h[:done])
        self._pending = [(t_us[done:], x[done:], y[done:], h[done:])] if done < t_us.size else []


#: How long the CPUs' idle time is sampled to find a spare core, s.
IDLE_SAMPLE_S = 0.05
#: Idle cores that make one to spare: a core for this process and at least half of one for the
#: world's (it takes about a third of the rig's CPU time).
IDLE_CORES_NEEDED = 1.5


def _cpu_jiffies(path: str = "/proc/stat") -> tuple[int, int] | None:
    """(idle, total) time of all CPUs from Linux's ``/proc/stat`` in clock ticks, or None
    where there is no such file."""
    try:
        with open(path, "rb") as f:
            fields = f.readline().split()
    except OSError:
        return None
    if len(fields) < 5 or fields[0] != b"cpu":
        return None
    # user nice system idle iowait irq softirq steal (guest time is inside user and nice)
    ticks = [int(v) for v in fields[1:9]]
    return ticks[3] + ticks[4], sum(ticks)


def idle_cores(sample_s: float = IDLE_SAMPLE_S, path: str = "/proc/stat") -> float | None:
    """Cores idle over the next ``sample_s`` seconds (0 .. the number of cores), or None
    where the CPUs' times cannot be read."""
    before = _cpu_jiffies(path)
    if before is None:
        return None
    time.sleep(sample_s)
    after = _cpu_jiffies(path)
    if after is None or after[1] <= before[1]:
        return None
    return (os.cpu_count() or 1) * (after[0] - before[0]) / (after[1] - before[1])


def spare_core() -> bool:
    """Whether this machine has a core to spare for the world's process: more than one core
    and, sampled now, IDLE_CORES_NEEDED of them idle (where the CPUs' times cannot be read, a
    one-minute load average at least one core below their number).

    Sampled rather than averaged: a 2-core machine that has run nothing but this program for
    the last minute shows a load average of about 1 from this program alone, yet has a core
    to spare.
    """
    cores = os.cpu_count() or 1
    if cores < 2:
        return False
    idle = idle_cores()
    if idle is None:
        return os.getloadavg()[0] <= cores - 1
    return idle >= IDLE_CORES_NEEDED


def _unwrap_steps(values: I64, bits: int) -> I64:
    """Cumulative forward steps of a wrapping counter: 0, then each step modulo 2**bits."""
    out = np.zeros(values.size, np.int64)
    if values.size > 1:
        np.cumsum((values[1:] - values[:-1]) % (1 << bits), out=out[1:])
    return out


def simulate(
    setup: BoardSetup,
    *,
    duration_s: float | None = None,
    out_dir: str | Path | None = None,
    window_s: float = DEFAULT_WINDOW_S,
    engine: str = "fast",
    requests: Sequence[tuple[float, str, Mapping[str, int | float]]] = (),
    progress: Callable[[float, float], None] | None = None,
    world_process: bool | None = None,
) -> dict[str, Any]:
    """Run the board of ``setup`` on the rig, write the files (if ``out_dir``) and return the
    summary.

    Args:
        setup: the board and its world (:class:`BoardSetup`).
        duration_s: simulated time (default: the scenario's settle + motion + tail).
        out_dir: directory for the files (created); ``None`` writes nothing. The files appear
            only once the run is complete (:class:`protocol.atomic.OutputFolder`, marker
            ``stats.json``); a failed or interrupted run leaves none of them.
        window_s: the rig's largest window (s); the files are the same for any value.
        engine: ``fast`` (the MCU's EXTI fast path) or ``reference`` (its scalar kernel):
            the same files, byte for byte, and the same statistics.
        requests: host requests sent on the board's link during the run, as
            ``(simulated s, message name, SI fields)``; the sequence byte counts from 1.
        progress: called with (simulated s, total s) after every window.
        world_process: compute the world ahead in a second process (nothing in this run
            changes it): the same files, on two cores. ``None``: when the machine has a core
            to spare (:func:`spare_core`; on a busy machine the second process waits for CPU
            time and the run takes longer than in one process).

    Returns:
        The summary (the keys of :data:`SUMMARY_KEYS` and more); also ``stats.json``'s
        ``summary``.

    Raises:
        OpwsError, ValueError: what :class:`Rig` refuses, before any file is written.
    """
    if engine not in ENGINES:
        raise ValueError(f"engine: expected fast or reference, got {engine!r}")
    wall0 = time.perf_counter()
    if world_process is None:
        world_process = spare_core()
    rig = Rig.from_setup(
        setup, window_s=window_s, fast=engine == "fast", world_process=world_process
    )
    try:
        return _simulate(
            rig, setup, duration_s, out_dir, window_s, engine, requests, progress, wall0
        )
    finally:
        rig.close()


def _simulate(
    rig: Rig,
    setup: BoardSetup,
    duration_s: float | None,
    out_dir: str | Path | None,
    window_s: float,
    engine: str,
    requests: Sequence[tuple[float, str, Mapping[str, int | float]]],
    progress: Callable[[float, float], None] | None,
    wall0: float,
) -> dict[str, Any]:
    link, calibration = setup.link, setup.calibration
    clock = rig.clock_hz
    todo = sorted(
        (
            (rig.cycles(t_s, "ceil"), k, name, fields)
            for k, (t_s, name, fields) in enumerate(requests)
        ),
        key=lambda r: (r[0], r[1]),
    )
    end = rig.world.end_cycle if duration_s is None else rig.cycles(duration_s, "ceil")
    point = POINTS[rig.factory_config["pose_point"]]
    files: dict[str, AtomicFile] = {}
    names = ["truth.tum", "estimate.tum", "capture.bin" if link == "serial" else "capture.log"]
    folder = None if out_dir is None else OutputFolder(out_dir, "stats.json")
    try:
        if folder is not None:
            for name in names:
                files[name] = folder.open(name)
            files["truth.tum"].write(
                f"# t x y z qx qy qz qw: true {point} in the board's field frame (s, m)\n".encode()
            )
            files["estimate.tum"].write(
                b"# t x y z qx qy qz qw: poses the board streamed, device time (s, m)\n"
            )
        cpu_us = clock // 1_000_000
        truth = _TruthTrack(point, clock, files.get("truth.tum"))
        est = _Estimate(link, rig.firmware.can_base_id, cpu_us, files.get("estimate.tum"))
        capture = files.get("capture.bin") or files.get("capture.log")
        window = rig.cycles(window_s, "ceil")
        while rig.now < end:
            stop = min(end, rig.now + window)
            if todo and todo[0][0] <= stop:
                stop = max(rig.now, todo[0][0])
            out = rig.advance(stop)
            if capture is not None:
                if link == "serial":
                    capture.write(out.serial_data)
                elif out.can_frames:
                    capture.write(
                        "".join(
                            f"({t / clock:.6f}) can0 {f.can_id:03X}#{f.data.hex().upper()} R\n"
                            for t, f in out.can_frames
                        ).encode()
                    )
            truth.add(out.truth)
            est.feed(out)
            est.settle(truth)
            while todo and todo[0][0] <= rig.now:
                _at, k, name, fields = todo.pop(0)
                rig.request(name, fields, seq=(k + 1) & 0xFF)
            if progress is not None:
                progress(rig.now / clock, end / clock)
        est.finish()
        est.settle(truth, final=True)
        truth.out.flush()
        est.out.flush()
        wall = time.perf_counter() - wall0
        summary = _summary(rig, est, truth, end, wall, calibration)
        summary["engine"] = engine
        if folder is not None:
            doc = {
                "summary": summary,
                "engine": {"name": engine, "fast_path_edges": rig.stats().fast_path_edges},
                "files": names,
                "factory_config": {
                    name: PARAMS_BY_NAME[name].from_raw(raw)
                    for name, raw in rig.factory_config.items()
                },
                "mcu": _mcu_stats(rig),
                "firmware": rig.firmware_counters(),
            }
            folder.open("stats.json").write((json.dumps(doc, indent=2) + "\n").encode())
            folder.commit()
    except BaseException:
        if folder is not None:
            folder.abort()  # interrupted or failed: no file of this run appears
        raise
    return summary


def _mcu_stats(rig: Rig) -> dict[str, Any]:
    st = rig.stats()
    return {
        "powered_cycles": st.powered_cycles,
        "busy_cycles": st.busy_cycles,
        "cpu_load": st.cpu_load,
        "irq": {
            name: {
                "count": s.count,
                "max_latency_cycles": s.latency_max,
                "mean_latency_cycles": round(s.latency_mean, 2),
                "body_cycles": s.body_cycles,
                "cycles": s.cycles,
            }
            for name, s in st.irqs.items()
            if s.count
        },
        "lost_edges_per_line": list(st.lost_edges),
        "exti_requests_per_line": list(st.exti_requests),
        "usart_overruns": st.usart_overruns,
        "usart_framing_errors": st.usart_framing_errors,
        "can_rx_overruns": st.can_rx_overruns,
        "timer_missed_updates": st.timer_missed_updates,
        "flash_errors": st.flash_errors,
        "events": st.events,
        "resets": st.resets,
    }


def _summary(
    rig: Rig, est: _Estimate, truth: _TruthTrack, end: int, wall: float, calibration: str
) -> dict[str, Any]:
    st = rig.stats()
    counters = rig.firmware_counters()
    sim = end / rig.clock_hz
    final_mm: float | None = None
    final_heading_deg: float | None = None
    if est.last is not None:
        t_us, x, y, h = est.last
        ref = truth.at(t_us * (rig.clock_hz // 1_000_000))
        if ref is not None:
            final_mm = 1000.0 * math.hypot(x - ref[0], y - ref[1])
            dh = (h - ref[2] + math.pi) % (2 * math.pi) - math.pi
            final_heading_deg = math.degrees(dh)
    path_mm = 1000.0 * truth.path_m
    device = counters.get("device", {})
    worst = est.max_error_m
    return {
        "scenario": rig.world.scenario.name,
        "profile": rig.world.profile.name,
        "seed": rig.world.seed,
        "run": rig.world.run_id,
        "decoder": rig.decoder,
        "link": rig.link,
        "calibration": calibration,
        "sim_seconds": round(sim, 6),
        "wall_seconds": round(wall, 3),
        "realtime_factor": round(sim / wall, 2) if wall > 0 else None,
        "cpu_load": round(st.cpu_load, 6),
        "irq": {
            name: {"count": s.count, "max_latency_cycles": s.latency_max}
            for name, s in st.irqs.items()
            if s.count
        },
        "lost_edges": int(sum(st.lost_edges)),
        "uart_overruns": int(sum(st.usart_overruns.values())),
        "gyro_frames_bad": int(counters.get("gyro", {}).get("frames_bad", 0)),
        "poses_sent": int(device.get("poses_queued", 0)),
        "poses_scheduled": int(device.get("poses_scheduled", 0)),
        "poses_dropped": int(device.get("poses_dropped", 0)),
        "poses_decoded": est.count,
        "poses_lost_by_seq": est.lost,
        "final_error_mm": None if final_mm is None else round(final_mm, 4),
        "final_heading_error_deg": None
        if final_heading_deg is None
        else round(final_heading_deg, 6),
        "max_error_mm": None if worst is None else round(1000.0 * worst, 4),
        "path_length_mm": round(path_mm, 3),
        "final_error_pct_of_path": round(100.0 * final_mm / path_mm, 4)
        if final_mm is not None and path_mm > 0
        else None,
        "state": counters.get("state"),
        "status_flags_seen": est.status_or,
        "illegal_transitions": sum(
            counters.get("encoders", {}).get(axis, {}).get("illegal", 0) for axis in ("x", "y")
        ),
        "timer_missed_updates": st.timer_missed_updates,
        "resets": len(st.resets),
    }
