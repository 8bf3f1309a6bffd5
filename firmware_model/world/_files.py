"""Writing a run to files: truth (TUM), gyro byte stream, encoder edges, run facts.

Files (all in one directory):

- ``truth.tum``: robot centre O_C, ``t x y z qx qy qz qw`` (s, m, unit quaternion of the
  heading about +Z), one row per physics step (100 us) plus the exact end; ``#`` header line.
- ``truth_odometer.tum``: the same for the odometer origin O_R.
- ``gyro.bin``: the raw gyro UART byte stream.
- ``gyro_bytes.csv``: ``# clock_hz=N``, header ``cycle,value``, one row per byte (the cycle at
  which its stop bit completes).
- ``encoders.csv``: ``# clock_hz=N``, header ``cycle,wheel,channel,level``, one row per edge
  (wheel ``x``/``y``, channel ``A``/``B``, new level 0/1). Every line is low at cycle 0.
- ``world.json``: scenario, profile, seed, clock, nominal and true configuration, totals.
"""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from firmware_model.world import _ascii as A
from firmware_model.world._chunk import INITIAL_LEVELS, TruthPoint, WorldChunk
from firmware_model.world._time import seconds_to_cycles
from firmware_model.world._world import World
from protocol.atomic import OutputFolder

TRUTH_FILES = {"truth.tum": "c", "truth_odometer.tum": "r"}
_EDGE_TEXT = [",x,A,0\n", ",x,A,1\n", ",x,B,0\n", ",x,B,1\n",
              ",y,A,0\n", ",y,A,1\n", ",y,B,0\n", ",y,B,1\n"]  # fmt: skip


def _tum_rows(
    cycle: np.ndarray, x: np.ndarray, y: np.ndarray, h: np.ndarray, clock_hz: int
) -> bytes:
    n = cycle.size
    t = cycle / clock_hz
    return A.rows(
        [
            A.fixed(t, 9),
            A.literal(" ", n),
            A.fixed(x, 9),
            A.literal(" ", n),
            A.fixed(y, 9),
            A.literal(" 0 0 0 ", n),
            A.fixed(np.sin(h / 2.0), 9),
            A.literal(" ", n),
            A.fixed(np.cos(h / 2.0), 9),
            A.literal("\n", n),
        ]
    )


class RunWriter:
    """Streams the chunks of a run into the output files of ``out`` (an :class:`OutputFolder`
    whose marker is ``world.json``: the files appear under their names only once complete)."""

    def __init__(self, out: OutputFolder, clock_hz: int) -> None:
        self.clock_hz = clock_hz
        self.tum = {name: out.open(name) for name in TRUTH_FILES}
        for name, fh in self.tum.items():
            point = "robot centre O_C" if TRUTH_FILES[name] == "c" else "odometer origin O_R"
            fh.write(f"# t x y z qx qy qz qw ({point}, field frame, s and m)\n".encode())
        self.bin = out.open("gyro.bin")
        self.gyro_csv = out.open("gyro_bytes.csv")
        self.gyro_csv.write(f"# clock_hz={clock_hz}\ncycle,value\n".encode())
        self.enc_csv = out.open("encoders.csv")
        self.enc_csv.write(f"# clock_hz={clock_hz}\ncycle,wheel,channel,level\n".encode())

    def write(self, c: WorldChunk) -> None:
        for name, fh in self.tum.items():
            if TRUTH_FILES[name] == "c":
                fh.write(
                    _tum_rows(
                        c.truth_cycle,
                        c.truth_x_c_m,
                        c.truth_y_c_m,
                        c.truth_heading_rad,
                        self.clock_hz,
                    )
                )
            else:
                fh.write(
                    _tum_rows(
                        c.truth_cycle,
                        c.truth_x_r_m,
                        c.truth_y_r_m,
                        c.truth_heading_rad,
                        self.clock_hz,
                    )
                )
        self.bin.write(c.gyro_value.tobytes())
        n = c.gyro_cycle.size
        self.gyro_csv.write(
            A.rows(
                [
                    A.integer(c.gyro_cycle),
                    A.literal(",", n),
                    A.integer(c.gyro_value),
                    A.literal("\n", n),
                ]
            )
        )
        code = c.edge_line.astype(np.int64) * 2 + c.edge_level
        self.enc_csv.write(A.rows([A.integer(c.edge_cycle), A.lookup(code, _EDGE_TEXT)]))

    def finish(self, end: TruthPoint) -> None:
        """Write the sample at the exact end (never a duplicate: chunks stop before it)."""
        for name, fh in self.tum.items():
            c = TRUTH_FILES[name]
            x = end.x_c_m if c == "c" else end.x_r_m
            y = end.y_c_m if c == "c" else end.y_r_m
            fh.write(
                _tum_rows(
                    np.array([end.cycle]),
                    np.array([x]),
                    np.array([y]),
                    np.array([end.heading_rad]),
                    self.clock_hz,
                )
            )


def write_run(
    world: World, out_dir: str | Path, duration_s: float | None = None, window_s: float = 1.0
) -> dict[str, Any]:
    """Run ``world`` to the end (or ``duration_s``) and write the files into ``out_dir``.

    The files are written atomically (:class:`protocol.atomic.OutputFolder`, marker
    ``world.json``): if the run fails or is interrupted, none of them appears and an older
    run's files there stay as they were.

    Returns:
        The run facts also written to ``world.json``.

    Raises:
        OutputError: the directory or a file cannot be written (disk full, permissions).
    """
    clock = world.clock_hz
    end = world.end_cycle if duration_s is None else seconds_to_cycles(duration_s, clock, "ceil")
    window = seconds_to_cycles(window_s, clock, "ceil")
    totals = {"edges": 0, "glitch_edges": 0, "gyro_bytes": 0, "frames": 0, "frames_faulted": 0}
    last_end: TruthPoint | None = None
    with OutputFolder(out_dir, "world.json") as out:
        writer = RunWriter(out, clock)
        while world.cycle < end or last_end is None:
            chunk = world.advance(min(end, world.cycle + window))
            writer.write(chunk)
            last_end = chunk.end
            totals["edges"] += int(chunk.edge_cycle.size)
            totals["glitch_edges"] += int(chunk.edge_glitch.sum())
            totals["gyro_bytes"] += int(chunk.gyro_value.size)
            totals["frames"] += int(chunk.frame_sample_cycle.size)
            totals["frames_faulted"] += int(np.count_nonzero(chunk.frame_fault))
        writer.finish(last_end)
        facts = {
            "scenario": world.scenario.name,
            "profile": world.profile.name,
            "seed": world.seed,
            "clock_hz": clock,
            "end_cycle": end,
            "duration_s": end / clock,
            "initial_levels": dict(zip(("X.A", "X.B", "Y.A", "Y.B"), INITIAL_LEVELS, strict=True)),
            "start_pose": dict(zip(("x_m", "y_m", "heading_rad"), world.start_pose, strict=True)),
            "end": asdict(last_end),
            "totals": totals,
            "nominal_config": world.nominal_config(),
            "true_calibration": world.true_calibration(),
            "run_diameter_m": list(world.run_diameter_m),
        }
        out.open("world.json").write((json.dumps(facts, indent=2) + "\n").encode())
    return facts
