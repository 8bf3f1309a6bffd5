"""What the world hands out per window: edges, gyro bytes, ground truth, frame facts."""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass, fields

import numpy as np
import numpy.typing as npt

I64 = npt.NDArray[np.int64]
U8 = npt.NDArray[np.uint8]
F64 = npt.NDArray[np.float64]

#: Encoder line numbers in ``WorldChunk.edge_line``.
LINE_NAMES = ("X.A", "X.B", "Y.A", "Y.B")
#: Levels of the four lines at cycle 0 (both encoders start in the both-low state).
INITIAL_LEVELS = (0, 0, 0, 0)


@dataclass(frozen=True)
class TruthPoint:
    """Ground truth at one exact cycle.

    Attributes:
        cycle: the cycle.
        x_c_m, y_c_m: robot centre O_C in the field frame (m).
        x_r_m, y_r_m: odometer origin O_R in the field frame (m).
        heading_rad: body heading, CCW positive, unwrapped (rad); the same for O_C and O_R.
        travel_x_m, travel_y_m: cumulative ground travel of each wheel's contact point along
            its rolling direction (m), signed.
    """

    cycle: int
    x_c_m: float
    y_c_m: float
    x_r_m: float
    y_r_m: float
    heading_rad: float
    travel_x_m: float
    travel_y_m: float


@dataclass(frozen=True, init=False)
class Handout:
    """The part of a :class:`WorldChunk` a board needs (:meth:`World.hand_out`): edges, gyro
    bytes and the truth of the reported points, with the same values as the chunk's."""

    edge_cycle: I64
    edge_line: U8
    edge_level: U8
    gyro_cycle: I64
    gyro_value: U8
    truth_cycle: I64
    truth_x_c_m: F64
    truth_y_c_m: F64
    truth_x_r_m: F64
    truth_y_r_m: F64
    truth_heading_rad: F64

    # (written out: the compiled build makes this a direct store per field, where the
    # generated __init__ of a frozen dataclass is interpreted, ~1.5 us a call)
    def __init__(
        self,
        edge_cycle: I64,
        edge_line: U8,
        edge_level: U8,
        gyro_cycle: I64,
        gyro_value: U8,
        truth_cycle: I64,
        truth_x_c_m: F64,
        truth_y_c_m: F64,
        truth_x_r_m: F64,
        truth_y_r_m: F64,
        truth_heading_rad: F64,
    ) -> None:
        object.__setattr__(self, "edge_cycle", edge_cycle)
        object.__setattr__(self, "edge_line", edge_line)
        object.__setattr__(self, "edge_level", edge_level)
        object.__setattr__(self, "gyro_cycle", gyro_cycle)
        object.__setattr__(self, "gyro_value", gyro_value)
        object.__setattr__(self, "truth_cycle", truth_cycle)
        object.__setattr__(self, "truth_x_c_m", truth_x_c_m)
        object.__setattr__(self, "truth_y_c_m", truth_y_c_m)
        object.__setattr__(self, "truth_x_r_m", truth_x_r_m)
        object.__setattr__(self, "truth_y_r_m", truth_y_r_m)
        object.__setattr__(self, "truth_heading_rad", truth_heading_rad)


@dataclass(frozen=True)
class WorldChunk:
    """Everything the world produced with ``start_cycle <= cycle < end_cycle``.

    Arrays are sorted by cycle. Edges at the same cycle are ordered by line (X.A, X.B, Y.A,
    Y.B). Joining the chunks of a run window by window (:meth:`concatenate`) gives exactly the
    arrays of one big run.

    Attributes:
        start_cycle, end_cycle: the window [start, end).
        edge_cycle, edge_line, edge_level: encoder edges: cycle, line (0 = X.A, 1 = X.B,
            2 = Y.A, 3 = Y.B), new level (0/1).
        edge_glitch: True for the two edges of a bounce pulse (not a real transition).
        gyro_cycle, gyro_value: UART bytes of the gyro: cycle at which the stop bit
            completes, byte value.
        truth_*: ground truth every physics step (100 us): cycle, O_C and O_R positions (m),
            heading (rad), cumulative wheel travel (m), and encoder shaft positions
            (counts, float, what the lines encode).
        frame_*: the gyro frames whose first start bit falls in the window (sent or not):
            sample cycle, start cycle, sequence counter, fault bits (see ``FAULT_*``) and the
            true heading change over the frame (rad).
        end: ground truth at exactly ``end_cycle``.
    """

    start_cycle: int
    end_cycle: int
    edge_cycle: I64
    edge_line: U8
    edge_level: U8
    edge_glitch: npt.NDArray[np.bool_]
    gyro_cycle: I64
    gyro_value: U8
    truth_cycle: I64
    truth_x_c_m: F64
    truth_y_c_m: F64
    truth_x_r_m: F64
    truth_y_r_m: F64
    truth_heading_rad: F64
    truth_travel_x_m: F64
    truth_travel_y_m: F64
    truth_counts_x: F64
    truth_counts_y: F64
    frame_sample_cycle: I64
    frame_start_cycle: I64
    frame_sequence: U8
    frame_fault: U8
    frame_true_dtheta_rad: F64
    end: TruthPoint

    @staticmethod
    def array_fields() -> list[str]:
        """Names of the array attributes (those that concatenate)."""
        return [
            f.name for f in fields(WorldChunk) if f.name not in ("start_cycle", "end_cycle", "end")
        ]

    @classmethod
    def concatenate(cls, chunks: Sequence[WorldChunk]) -> WorldChunk:
        """Join consecutive chunks into one covering their whole span."""
        if not chunks:
            raise ValueError("concatenate: expected at least one chunk")
        for a, b in itertools.pairwise(chunks):
            if a.end_cycle != b.start_cycle:
                raise ValueError(
                    f"concatenate: chunks not consecutive ({a.end_cycle} != {b.start_cycle})"
                )
        arrays = {
            name: np.concatenate([getattr(c, name) for c in chunks]) for name in cls.array_fields()
        }
        return cls(
            start_cycle=chunks[0].start_cycle,
            end_cycle=chunks[-1].end_cycle,
            end=chunks[-1].end,
            **arrays,
        )

    def gyro_bytes(self) -> bytes:
        """The gyro byte stream of the window."""
        return self.gyro_value.tobytes()
