"""The world: robot base, passive wheels, encoders and gyro, stepped window by window.

Physics runs on a fixed grid of 100 us steps (``STEP_S``). Over each step the body moves with a
constant twist (an SE(2) arc), so the pose, every wheel's travel and the heading at any cycle
inside the step are exact functions of that twist. ``advance(until)`` computes whole steps up
to the first boundary at or after ``until`` and hands out what has ``cycle < until``; events
are never earlier than the start of the step that makes them, so nothing computed later can
land in a window already handed out, and any split into windows gives the same run bit for bit.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Mapping
from dataclasses import replace
from typing import Any

import numpy as np
import numpy.typing as npt

from firmware_model.world._chunk import Handout, TruthPoint, WorldChunk
from firmware_model.world._encoder import Edges, Encoder, initial_position_range
from firmware_model.world._errors import WorldConfigError, WorldError
from firmware_model.world._gyro import FrameRecords, Gyro
from firmware_model.world._hardware import (
    Hardware,
    TrueGeometry,
    nominal_config,
    true_calibration,
    true_geometry,
)
from firmware_model.world._kvh import FRAME_BYTES
from firmware_model.world._profile import Profile, load_profile
from firmware_model.world._scenario import Scenario, load_scenario
from firmware_model.world._se2 import chord_to_twist, twist_to_chord, twist_to_chord_1
from firmware_model.world._time import seconds_to_cycles
from firmware_model.world._wheels import Wheel

F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]
U8 = npt.NDArray[np.uint8]

#: Physics step (s): truth samples, wheel positions and command changes happen on this grid.
STEP_S = 0.0001
#: Steps computed per batch at most (bounds memory in long windows).
MAX_BATCH_STEPS = 10_000
#: Most steps computed ahead of the last window (speculation, undone by a command).
MAX_LOOKAHEAD_STEPS = 1000
#: Windows without a command or release before the world starts computing ahead.
QUIET_WINDOWS = 4

_TRUTH_KEYS = (
    "cycle",
    "x_c",
    "y_c",
    "x_r",
    "y_r",
    "heading",
    "travel_x",
    "travel_y",
    "counts_x",
    "counts_y",
    # twist and wheel travel of the step that ends at the sample:
    "u",
    "w",
    "phi",
    "ds_x",
    "ds_y",
)


def run_key(scenario_name: str, speed_mps: float | None) -> int:
    """The default run of a scenario at a speed: a stable 32-bit digest (CRC-32) of both."""
    text = scenario_name if speed_mps is None else f"{scenario_name}@{float(speed_mps)!r}"
    return zlib.crc32(text.encode())


class World:
    """The plant the firmware senses, advanced window by window.

    Args:
        scenario: a :class:`Scenario` or a built-in name / file path.
        profile: a :class:`Profile` or a built-in name / file path.
        seed: seed of every random stream of the run.
        clock_hz: MCU clock (Hz); 100 us and the gyro period must be whole numbers of cycles.
        hardware: overrides of :class:`Hardware` fields (after the scenario's own).
        speed_mps: cruise speed for every line and arc when ``scenario`` is a name.
        run: which run of this seed: every random stream comes from ``(seed, run)``. ``None``
            (default) derives it from the scenario's name and ``speed_mps``
            (:func:`run_key`), so the same scenario at two speeds gives independent runs
            (diameter jitter, initial pose error, floor noise ...) and the same arguments
            give the same run bit for bit.

    Raises:
        WorldConfigError: a bad scenario, profile, hardware field or clock.
    """

    def __init__(
        self,
        scenario: Scenario | str = "idle",
        profile: Profile | str = "ideal",
        seed: int = 0,
        clock_hz: int = 168_000_000,
        hardware: Mapping[str, Any] | None = None,
        speed_mps: float | None = None,
        run: int | None = None,
    ) -> None:
        self.scenario = (
            load_scenario(scenario, speed_mps) if isinstance(scenario, str) else scenario
        )
        self.profile = load_profile(profile) if isinstance(profile, str) else profile
        if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
            raise ValueError(f"seed: expected a non-negative integer, got {seed!r}")
        self.seed = seed
        if run is None:
            run = run_key(self.scenario.name, speed_mps)
        if not isinstance(run, int) or isinstance(run, bool) or not 0 <= run < 2**32:
            raise ValueError(f"run: expected an integer 0..2^32-1, got {run!r}")
        self.run_id = run
        self.clock_hz = clock_hz
        try:
            self.step_cycles = seconds_to_cycles(STEP_S, clock_hz)
        except ValueError as err:
            raise WorldConfigError(
                f"clock_hz: expected a multiple of 10000 Hz, got {clock_hz}"
            ) from err
        hw = Hardware().with_overrides(self.scenario.hardware, "scenario hardware")
        self.hardware = hw.with_overrides(hardware, "hardware")
        self.geometry: TrueGeometry = true_geometry(self.hardware, self.profile)
        self.dt_s = self.step_cycles / clock_hz

        streams = np.random.SeedSequence(seed, spawn_key=(run,)).spawn(12)
        gens = [np.random.Generator(np.random.PCG64(s)) for s in streams]
        # The reference measurements (tape measure) have their own stream: taking one never
        # changes anything else of the run.
        self._rng_reference = gens[11]
        const = gens[0]
        p, geo = self.profile, self.geometry
        z = const.standard_normal(5)
        u = const.random(4)
        sx, sy, sh = self.scenario.start
        self.start_pose = (
            float(sx + p.initial_x_std_m * z[0]),
            float(sy + p.initial_y_std_m * z[1]),
            float(sh + math.radians(p.initial_heading_std_deg) * z[2]),
        )
        self.run_diameter_m = (
            float(geo.diameter_x_m * (1.0 + p.wheel_x.run_scale_std * z[3])),
            float(geo.diameter_y_m * (1.0 + p.wheel_y.run_scale_std * z[4])),
        )
        self._wheels: list[Wheel] = []
        self._encoders: list[Encoder] = []
        for i, (werr, enc, cpr, rollers) in enumerate(
            (
                (p.wheel_x, p.encoder_x, self.hardware.counts_per_rev_x, self.hardware.rollers_x),
                (p.wheel_y, p.encoder_y, self.hardware.counts_per_rev_y, self.hardware.rollers_y),
            )
        ):
            lo, hi = initial_position_range(enc)
            q0 = lo + (hi - lo) * (0.05 + 0.9 * float(u[i]))
            self._wheels.append(
                Wheel(
                    werr,
                    self.run_diameter_m[i],
                    rollers,
                    cpr,
                    enc.direction,
                    q0,
                    2.0 * math.pi * float(u[2 + i]),
                    self.dt_s,
                    gens[1 + i],
                    gens[3 + i],
                    gens[5 + i],
                )
            )
            self._encoders.append(Encoder(enc, q0, clock_hz, gens[7 + i]))
        self._gyro = Gyro(
            p.gyro,
            self.hardware.gyro_rate_hz,
            self.hardware.gyro_baud,
            clock_hz,
            gens[9],
            gens[10],
        )
        self._gyro.theta_last = self.start_pose[2]
        # Wheel geometry relative to O_C (body frame): rolling direction, axle direction and
        # contact point.
        cx, cy = geo.centre_m
        self._wheel_geo = [
            (geo.u_x, geo.axle_x, (geo.contact_x_m[0] - cx, geo.contact_x_m[1] - cy)),
            (geo.u_y, geo.axle_y, (geo.contact_y_m[0] - cx, geo.contact_y_m[1] - cy)),
        ]
        self._axle = [p.wheel_x.axle_coupling != 0.0, p.wheel_y.axle_coupling != 0.0]

        # Motion state at the last computed boundary.
        self._k = 0  # physics steps computed
        self._cursor = 0  # first cycle not handed out
        self._pose = self.start_pose
        self._v_last = (0.0, 0.0, 0.0)  # body velocity over the last step (m/s, m/s, rad/s)
        self._mode = "scenario"
        self._scen_steps = 0  # scenario time in steps (frozen while commanded)
        self._cmd: tuple[int, tuple[float, float, float], tuple[float, float, float]] | None = None
        # States at the starts of the speculations (step index ascending): a command or
        # release goes back to the last one at or before its step boundary.
        self._snaps: list[dict[str, Any]] = []
        self._quiet = 0  # windows since the last command or release
        # The last truth sample handed out: the arrays it was handed out in, and its index.
        self._last_sample: tuple[dict[str, np.ndarray], int] | None = None

        self._pend_edges: dict[str, np.ndarray] = {
            "cycle": np.zeros(0, np.int64),
            "line": np.zeros(0, np.uint8),
            "level": np.zeros(0, np.uint8),
            "glitch": np.zeros(0, bool),
        }
        self._pend_frames = FrameRecords.empty()
        # UART bytes not handed out: of the frames taken, then of the first ``_ahead``
        # pending frames, rendered ahead (``_ahead_seq``: the gyro's last sequence sent
        # before them).
        self._pend_bytes = (np.zeros(0, np.int64), np.zeros(0, np.uint8))
        self._b0 = 0  # the first _b0 pending bytes are handed out already
        self._ahead = 0
        self._ahead_seq = -1
        self._pend_truth: dict[str, np.ndarray] = self._initial_truth()
        # The pending truth whose first cycle is _grid_c0 (a sample every step from there).
        self._grid_of: dict[str, np.ndarray] | None = None
        self._grid_c0 = 0
        # The first _e0 pending edges, _f0 pending frames and _t0 pending truth samples are
        # handed out already (cut off by _settle before the pending arrays are joined or kept).
        self._e0 = self._f0 = self._t0 = 0
        x, y, h = self.start_pose
        c, s = math.cos(h), math.sin(h)
        cxo, cyo = self.geometry.centre_m
        self._truth_now: TruthPoint | None = TruthPoint(
            0, x, y, x - (c * cxo - s * cyo), y - (s * cxo + c * cyo), h, 0.0, 0.0
        )  # fmt: skip
        self._end_args: tuple[Any, ...] | None = None  # of the truth at the cursor, if not yet

    # ------------------------------------------------------------------ public API
    @property
    def cycle(self) -> int:
        """First cycle not handed out yet (the end of the last window)."""
        return self._cursor

    @property
    def end_cycle(self) -> int:
        """Natural end of the run: settle + motion + tail of the scenario, rounded up."""
        return seconds_to_cycles(self.scenario.duration_s, self.clock_hz, "ceil")

    @property
    def step_boundary(self) -> int:
        """Cycle from which a command or release given now takes effect (the first physics
        step boundary at or after :attr:`cycle`)."""
        return -(-self._cursor // self.step_cycles) * self.step_cycles

    @property
    def truth_now(self) -> TruthPoint:
        """Ground truth at :attr:`cycle` (the end of the last window handed out)."""
        if self._truth_now is None:  # computed when first asked for (hand_out)
            assert self._end_args is not None
            self._truth_now = self._end_point(*self._end_args)
        return self._truth_now

    @property
    def reference_std_m(self) -> float:
        """1-sigma error of a reference length or coordinate (the profile's tape measure)."""
        return self.profile.reference_std_m

    @property
    def reference_heading_std_rad(self) -> float:
        """1-sigma error of a reference heading measurement."""
        return math.radians(self.profile.reference_heading_std_deg)

    def measure_point(self) -> tuple[float, float]:
        """The robot centre O_C now, as a tape measure on the floor reads it (field frame, m).

        Each coordinate carries an independent N(0, reference_std_m^2) error drawn from the
        reference stream of this run: a measurement never changes the rest of the run, and
        the same sequence of measurements at the same cycles gives the same values.
        """
        t = self.truth_now
        z = self._rng_reference.standard_normal(2)
        sd = self.profile.reference_std_m
        return (t.x_c_m + sd * float(z[0]), t.y_c_m + sd * float(z[1]))

    def measure_length(self, x0_m: float, y0_m: float) -> float:
        """The tape-measured distance from the floor mark ``(x0_m, y0_m)`` to O_C now (m).

        One reading: the true distance plus N(0, reference_std_m^2) (reference stream).
        """
        t = self.truth_now
        z = float(self._rng_reference.standard_normal())
        return math.hypot(t.x_c_m - x0_m, t.y_c_m - y0_m) + self.profile.reference_std_m * z

    def measure_heading(self) -> float:
        """The body heading now as measured (rad, unwrapped), with the profile's heading noise."""
        z = float(self._rng_reference.standard_normal())
        return self.truth_now.heading_rad + self.reference_heading_std_rad * z

    def nominal_config(self) -> dict[str, float | int]:
        """Firmware configuration of the nominal robot (``protocol.catalogue`` PARAMS names)."""
        return nominal_config(self.hardware)

    def true_calibration(self) -> dict[str, float | int]:
        """Configuration that makes the firmware exact for this profile (mean truth)."""
        return true_calibration(self.hardware, self.profile)

    def command(self, vx_mps: float, vy_mps: float, omega_radps: float) -> None:
        """Drive the base with body velocities of O_C from the next step boundary on.

        The base follows with its first-order lag and acceleration limits; the scenario's
        clock stops until :meth:`release`.

        Raises:
            ValueError: a non-finite value or one beyond the hardware limits.
        """
        hw = self.hardware
        values = (vx_mps, vy_mps, omega_radps)
        if not all(isinstance(v, int | float) and math.isfinite(v) for v in values):
            raise ValueError(f"command: expected finite velocities, got {values!r}")
        if math.hypot(vx_mps, vy_mps) > hw.max_speed_mps or abs(omega_radps) > hw.max_omega_radps:
            raise ValueError(
                f"command: expected |v| <= {hw.max_speed_mps:g} m/s and |omega| <= "
                f"{hw.max_omega_radps:g} rad/s, got ({vx_mps:g}, {vy_mps:g}, {omega_radps:g})"
            )
        self._rewind()
        v0 = self._velocity_now()
        self._cmd = (self._k, v0, (float(vx_mps), float(vy_mps), float(omega_radps)))
        self._mode = "command"

    def release(self) -> None:
        """Hand the base back to the scenario, which resumes where it was suspended.

        Raises:
            WorldError: the base's velocity differs from the scenario's by more than one
                step of acceleration (stop the base first, or release at a pause).
        """
        if self._mode != "command":
            return
        self._rewind()
        now = self._velocity_now()
        want = self._scenario_velocity(self._scen_steps)
        hw = self.hardware
        lin = math.hypot(now[0] - want[0], now[1] - want[1])
        ang = abs(now[2] - want[2])
        if (
            lin > hw.max_accel_mps2 * self.dt_s + 1e-9
            or ang > hw.max_alpha_radps2 * self.dt_s + 1e-9
        ):
            raise WorldError(
                f"release: the base moves at ({now[0]:.4g}, {now[1]:.4g} m/s, {now[2]:.4g} rad/s)"
                f" but the scenario continues at ({want[0]:.4g}, {want[1]:.4g}, {want[2]:.4g}):"
                " bring the base to the scenario's velocity first"
            )
        self._mode = "scenario"
        self._cmd = None

    def inject_gyro_fault(self, kind: str, count: int = 1) -> None:
        """Fault the gyro from now on: frames whose first byte starts at or after :attr:`cycle`.

        Args:
            kind: ``crc`` (corrupt the CRC of the next ``count`` frames), ``drop`` (do not
                send them, the sequence still counts), ``stuck`` (repeat the last sequence
                number), ``status`` (report a z-gyro fault in the status byte), ``stop``
                (go silent until ``resume``), ``resume``.
            count: frames affected (crc, drop, stuck, status).
        """
        self._gyro.inject(self._cursor, kind, count)
        self._unrender_ahead()

    def advance(self, until_cycle: int) -> WorldChunk:
        """Produce everything with ``cycle < until_cycle`` not produced before.

        Raises:
            ValueError: ``until_cycle`` is before the current cycle.
        """
        self._compute_for(until_cycle)
        chunk = self._emit(until_cycle)
        self._cursor = until_cycle
        return chunk

    def _compute_for(self, until_cycle: int) -> None:
        """Compute every step a hand-out up to ``until_cycle`` needs (and speculate ahead)."""
        if not isinstance(until_cycle, int) or until_cycle < self._cursor:
            raise ValueError(
                f"advance: expected an integer cycle >= {self._cursor}, got {until_cycle!r}"
            )
        target = -(-until_cycle // self.step_cycles)
        if self._k < target:
            self._compute_to(target)
            self._snaps = []
            self._quiet += 1
            if self._quiet >= QUIET_WINDOWS:
                # Compute ahead; a command or release in the next windows undoes it.
                ahead = min(MAX_LOOKAHEAD_STEPS, 10 << min(self._quiet - QUIET_WINDOWS, 10))
                self._snaps = [self._snapshot()]
                self._compute_to(target + ahead)
        else:
            # Speculations that started before this boundary but after another that did are
            # no longer needed to go back to it.
            snaps = self._snaps
            while len(snaps) > 1 and snaps[1]["k"] <= target:
                snaps.pop(0)

    def peek_edges(self, until_cycle: int) -> tuple[I64, U8, U8]:
        """The encoder edges not handed out yet with ``cycle < until_cycle`` (all at or after
        :attr:`cycle`): cycle, line, level, computed ahead as needed. The hand-out does not
        move: :meth:`advance` hands the same edges out again.

        They are speculative: a command or release recomputes the run from its
        :attr:`step_boundary` on, so the edges from there on may change; those before it
        stay as they are.
        """
        target = -(-until_cycle // self.step_cycles)
        if self._k < target:
            if not self._snaps or self._snaps[-1]["k"] != self._k:
                self._snaps.append(self._snapshot())
            self._compute_to(target)
        pe, e0 = self._pend_edges, self._e0
        m = int(np.searchsorted(pe["cycle"], until_cycle, side="left"))
        return pe["cycle"][e0:m], pe["line"][e0:m], pe["level"][e0:m]

    def run(self, duration_s: float | None = None, window_s: float = 1.0) -> WorldChunk:
        """Advance to the end of the run (default: :attr:`end_cycle`) and join the windows."""
        end = (
            self.end_cycle
            if duration_s is None
            else seconds_to_cycles(duration_s, self.clock_hz, "ceil")
        )
        window = seconds_to_cycles(window_s, self.clock_hz, "ceil")
        chunks: list[WorldChunk] = []
        while self._cursor < end or not chunks:
            chunks.append(self.advance(min(end, self._cursor + window)))
        return WorldChunk.concatenate(chunks)

    # ------------------------------------------------------------------ motion
    def _scenario_poses(self, s0: int, n: int) -> tuple[F64, F64, F64]:
        t = (s0 + np.arange(n + 1, dtype=np.int64)) * self.step_cycles / self.clock_hz
        return self.scenario.poses(t)

    def _scenario_twist(self, s0: int, n: int) -> tuple[F64, F64, F64]:
        x, y, h = self._scenario_poses(s0, n)
        dx, dy, dh = np.diff(x), np.diff(y), np.diff(h)
        c, s = np.cos(h[:-1]), np.sin(h[:-1])
        bx, by = c * dx + s * dy, -s * dx + c * dy
        u, w = chord_to_twist(bx, by, dh)
        return u, w, dh

    def _scenario_velocity(self, s0: int) -> tuple[float, float, float]:
        u, w, phi = self._scenario_twist(s0, 1)
        return (float(u[0]) / self.dt_s, float(w[0]) / self.dt_s, float(phi[0]) / self.dt_s)

    def _command_velocity(self, k: I64) -> tuple[F64, F64, F64]:
        """Body velocity of O_C at step boundaries ``k`` under the current command."""
        assert self._cmd is not None
        k0, v0, c = self._cmd
        hw = self.hardware
        t = ((k - k0) * self.dt_s).astype(np.float64)
        ex, ey, ew = c[0] - v0[0], c[1] - v0[1], c[2] - v0[2]
        lin = self._approach(math.hypot(ex, ey), hw.max_accel_mps2, hw.motor_lag_s, t)
        ang = self._approach(abs(ew), hw.max_alpha_radps2, hw.motor_lag_s, t)
        norm = math.hypot(ex, ey)
        ux, uy = (ex / norm, ey / norm) if norm > 0 else (0.0, 0.0)
        sw = 1.0 if ew >= 0 else -1.0
        return c[0] - ux * lin, c[1] - uy * lin, c[2] - sw * ang

    @staticmethod
    def _approach(e0: float, limit: float, tau: float, t: F64) -> F64:
        """Remaining error of a first-order lag whose rate is capped at ``limit``."""
        if e0 == 0.0:
            return np.zeros(t.shape)
        if tau <= 0.0:
            return np.maximum(0.0, e0 - limit * t)
        t1 = max(0.0, (e0 - limit * tau) / limit)
        e1 = min(e0, limit * tau)
        return np.where(t < t1, e0 - limit * t, e1 * np.exp(-(t - t1) / tau))

    def _velocity_now(self) -> tuple[float, float, float]:
        if self._mode == "command":
            vx, vy, w = self._command_velocity(np.array([self._k]))
            return (float(vx[0]), float(vy[0]), float(w[0]))
        return self._v_last

    # ------------------------------------------------------------------ speculation
    def _compute_to(self, target: int) -> None:
        while self._k < target:
            self._compute(min(target - self._k, MAX_BATCH_STEPS))

    def _snapshot(self) -> dict[str, Any]:
        """Everything :meth:`_compute` changes, to undo a speculation."""
        self._settle()
        return {
            "k": self._k, "pose": self._pose, "v_last": self._v_last, "mode": self._mode,
            "scen": self._scen_steps, "cmd": self._cmd,
            "wheels": [
                (replace(w.state), *(g.bit_generator.state for g in w.generators()))
                for w in self._wheels
            ],
            "encoders": [
                (e.q_prev, e.n_prev, e.last_cycle, e.rng.bit_generator.state)
                for e in self._encoders
            ],
            "gyro": (
                self._gyro.k, self._gyro.theta_last, self._gyro.v_last, self._gyro.gm,
                self._gyro.rng.bit_generator.state,
            ),
            "edges": self._pend_edges, "truth": self._pend_truth, "frames": self._pend_frames,
        }  # fmt: skip

    def _rewind(self) -> None:
        """Bring the computed physics back to :attr:`step_boundary` (undo speculation)."""
        self._quiet = 0
        self._unrender_ahead()
        b = self.step_boundary // self.step_cycles
        if self._k > b:
            usable = [snap for snap in self._snaps if snap["k"] <= b]
            assert usable
            snap = usable[-1]
            self._k, self._pose, self._v_last = snap["k"], snap["pose"], snap["v_last"]
            self._mode, self._scen_steps, self._cmd = snap["mode"], snap["scen"], snap["cmd"]
            for wheel, (state, *rng) in zip(self._wheels, snap["wheels"], strict=True):
                wheel.state = replace(state)
                for g, st in zip(wheel.generators(), rng, strict=True):
                    g.bit_generator.state = st
            for enc, (q, n, last, st) in zip(self._encoders, snap["encoders"], strict=True):
                enc.q_prev, enc.n_prev, enc.last_cycle = q, n, last
                enc.rng.bit_generator.state = st
            gy = self._gyro
            gy.k, gy.theta_last, gy.v_last, gy.gm, gy.rng.bit_generator.state = snap["gyro"]
            self._pend_edges, self._pend_truth = snap["edges"], snap["truth"]
            self._pend_frames = snap["frames"]
            self._e0 = self._f0 = self._t0 = 0
            self._compute_to(b)
            # What was handed out since the snapshot came out again, identical: drop it.
            cur = self._cursor
            pe, pt, fr = self._pend_edges, self._pend_truth, self._pend_frames
            m = int(np.searchsorted(pe["cycle"], cur, side="left"))
            self._pend_edges = {key: arr[m:] for key, arr in pe.items()}
            m = int(np.searchsorted(pt["cycle"], cur, side="left"))
            self._pend_truth = {key: arr[m:] for key, arr in pt.items()}
            self._pend_frames = fr.take(slice(int(np.searchsorted(fr.start_cycle, cur)), None))
        self._snaps = []

    # ------------------------------------------------------------------ one batch
    def _settle(self) -> None:
        """Cut the handed-out head off the pending edges, frames and truth (``_e0``, ...)."""
        if self._f0:
            f0, self._f0 = self._f0, 0
            self._pend_frames = self._pend_frames.take(slice(f0, None))
        if self._e0:
            e0, self._e0 = self._e0, 0
            self._pend_edges = {key: arr[e0:] for key, arr in self._pend_edges.items()}
        if self._t0:
            t0, self._t0 = self._t0, 0
            self._pend_truth = {key: arr[t0:] for key, arr in self._pend_truth.items()}

    def _compute(self, n: int) -> None:
        self._settle()
        k0, G, dt = self._k, self.step_cycles, self.dt_s
        if self._mode == "scenario":
            u, w, phi = self._scenario_twist(self._scen_steps, n)
            self._scen_steps += n
        else:
            vx, vy, om = self._command_velocity(k0 + np.arange(n + 1, dtype=np.int64))
            u = 0.5 * (vx[:-1] + vx[1:]) * dt
            w = 0.5 * (vy[:-1] + vy[1:]) * dt
            phi = 0.5 * (om[:-1] + om[1:]) * dt
        x0, y0, h0 = self._pose
        heading = np.cumsum(np.concatenate(([h0], phi)))
        dx_b, dy_b = twist_to_chord(u, w, phi)
        c, s = np.cos(heading[:-1]), np.sin(heading[:-1])
        xs = np.cumsum(np.concatenate(([x0], c * dx_b - s * dy_b)))
        ys = np.cumsum(np.concatenate(([y0], s * dx_b + c * dy_b)))
        # Wheels: travel = u_wheel . (v + omega z x r) * dt, r from O_C to the contact point.
        travel, counts, ds_all = [], [], []
        edges: list[Edges] = []
        for (uw, nw, r), axle, wheel, enc in zip(
            self._wheel_geo, self._axle, self._wheels, self._encoders, strict=True
        ):
            vx, vy = u - phi * r[1], w + phi * r[0]
            ds = uw[0] * vx + uw[1] * vy
            tr, q = wheel.step(ds, nw[0] * vx + nw[1] * vy if axle else None)
            ds_all.append(ds)
            travel.append(tr)
            counts.append(q)
            edges.append(enc.edges(q, k0 * G, G))
        self._push_edges(edges)
        # Gyro frames sampled in (k0 G, (k0 + n) G].
        gyro = self._gyro
        last = (k0 + n) * G // gyro.period
        if last > gyro.k:
            ts = gyro.period * np.arange(gyro.k + 1, last + 1, dtype=np.int64)
            j = (ts - 1) // G - k0
            frac = (ts - (k0 + j) * G) / G
            th = heading[j] + phi[j] * frac
            cj, sj = np.cos(th), np.sin(th)
            bvx, bvy = u[j] / dt, w[j] / dt
            rec = gyro.sample(
                k0 * G, (k0 + n) * G, th, (cj * bvx - sj * bvy, sj * bvx + cj * bvy), ts
            )
            self._pend_frames = self._pend_frames.join(rec)
        # Truth at the step ends.
        cxo, cyo = self.geometry.centre_m
        ch, sh = np.cos(heading[1:]), np.sin(heading[1:])
        truth = {
            "cycle": (k0 + 1 + np.arange(n, dtype=np.int64)) * G,
            "x_c": xs[1:],
            "y_c": ys[1:],
            "x_r": xs[1:] - (ch * cxo - sh * cyo),
            "y_r": ys[1:] - (sh * cxo + ch * cyo),
            "heading": heading[1:],
            "travel_x": travel[0],
            "travel_y": travel[1],
            "counts_x": counts[0],
            "counts_y": counts[1],
            "u": u,
            "w": w,
            "phi": phi,
            "ds_x": ds_all[0],
            "ds_y": ds_all[1],
        }
        self._pend_truth = {
            key: np.concatenate((self._pend_truth[key], truth[key])) for key in _TRUTH_KEYS
        }
        self._pose = (float(xs[-1]), float(ys[-1]), float(heading[-1]))
        self._v_last = (float(u[-1]) / dt, float(w[-1]) / dt, float(phi[-1]) / dt)
        self._k = k0 + n

    def _push_edges(self, edges: list[Edges]) -> None:
        """Merge new edges into the pending ones, sorted by (cycle, line)."""
        pe = self._pend_edges
        merged = {
            "cycle": np.concatenate([pe["cycle"], *(e.cycle for e in edges)]),
            "line": np.concatenate(
                [pe["line"], *((e.line + 2 * i).astype(np.uint8) for i, e in enumerate(edges))]
            ),
            "level": np.concatenate([pe["level"], *(e.level for e in edges)]),
            "glitch": np.concatenate([pe["glitch"], *(e.glitch for e in edges)]),
        }
        order = np.lexsort((merged["line"], merged["cycle"]))
        self._pend_edges = {key: arr[order] for key, arr in merged.items()}

    def _initial_truth(self) -> dict[str, np.ndarray]:
        x, y, h = self.start_pose
        cx, cy = self.geometry.centre_m
        c, s = math.cos(h), math.sin(h)
        values = {
            "cycle": np.zeros(1, np.int64),
            "x_c": np.array([x]),
            "y_c": np.array([y]),
            "x_r": np.array([x - (c * cx - s * cy)]),
            "y_r": np.array([y - (s * cx + c * cy)]),
            "heading": np.array([h]),
            "travel_x": np.zeros(1),
            "travel_y": np.zeros(1),
            "counts_x": np.array([self._wheels[0].q0]),
            "counts_y": np.array([self._wheels[1].q0]),
        }
        for key in ("u", "w", "phi", "ds_x", "ds_y"):
            values[key] = np.zeros(1)
        return values

    # ------------------------------------------------------------------ hand-out
    def _end_point(
        self,
        until: int,
        pending: dict[str, np.ndarray],
        first: int,
        last: tuple[dict[str, np.ndarray], int] | None,
    ) -> TruthPoint:
        """Truth at exactly ``until``: a sample, or the last one (``last``) moved along the
        next step (the first pending sample: ``pending``'s sample ``first``)."""
        G = self.step_cycles
        nxt = {key: float(pending[key][first]) for key in ("u", "w", "phi", "ds_x", "ds_y")}
        if until % G == 0:
            base = {key: float(arr[first]) for key, arr in pending.items()}
            f = 0.0
        else:
            assert last is not None
            arrays, i = last
            base = {key: float(arr[i]) for key, arr in arrays.items()}
            f = (until - (until // G) * G) / G
        dx, dy = twist_to_chord_1(nxt["u"] * f, nxt["w"] * f, nxt["phi"] * f)
        h0 = base["heading"]
        c0, s0 = math.cos(h0), math.sin(h0)
        x = base["x_c"] + (c0 * dx - s0 * dy)
        y = base["y_c"] + (s0 * dx + c0 * dy)
        h = h0 + nxt["phi"] * f
        cx, cy = self.geometry.centre_m
        c, s = math.cos(h), math.sin(h)
        return TruthPoint(
            cycle=until,
            x_c_m=x,
            y_c_m=y,
            x_r_m=x - (c * cx - s * cy),
            y_r_m=y - (s * cx + c * cy),
            heading_rad=h,
            travel_x_m=base["travel_x"] + nxt["ds_x"] * f,
            travel_y_m=base["travel_y"] + nxt["ds_y"] * f,
        )

    def _take(self, until: int) -> tuple[Any, ...]:
        """Hand out everything before ``until``: (edges, gyro bytes, truth, frames or None,
        their faults); the truth at ``until`` is computed when asked for."""
        pe, e0 = self._pend_edges, self._e0
        m = max(e0, int(pe["cycle"].searchsorted(until, "left")))
        out_e = {key: arr[e0:m] for key, arr in pe.items()}
        self._e0 = m

        frames, f0 = self._pend_frames, self._f0
        nf = max(f0, int(frames.start_cycle.searchsorted(until, "left")))
        now = fault = None
        if nf > f0:
            fault = self._render(frames, f0, nf, True)
            now = frames.take(slice(f0, nf))
            self._f0 = nf
        gyro = self._take_bytes(until)
        pt, t0 = self._pend_truth, self._t0
        mt = self._take_truth(until)
        out_t = {key: arr[t0:mt] for key, arr in pt.items()}
        return out_e, gyro, out_t, now, fault

    def _take_bytes(self, until: int) -> tuple[I64, U8]:
        """The pending gyro bytes before ``until`` (their head ``_b0`` is handed out)."""
        pc, pv = self._pend_bytes
        b0 = self._b0
        mb = max(b0, int(pc.searchsorted(until, "left")))
        self._b0 = mb
        return pc[b0:mb], pv[b0:mb]

    def _take_truth(self, until: int) -> int:
        """Hand out the pending truth samples before ``until``: the new ``_t0`` (the samples
        from the old one on are handed out now)."""
        pt, t0 = self._pend_truth, self._t0
        cyc = pt["cycle"]
        if pt is not self._grid_of:  # (the pending samples are at consecutive step ends)
            self._grid_of = pt
            self._grid_c0 = int(cyc[0]) if cyc.size else 0
        G = self.step_cycles
        mt = max(t0, min(int(cyc.size), -(-(until - self._grid_c0) // G)))
        self._t0 = mt
        if mt > t0:
            self._last_sample = (pt, mt - 1)  # the last sample handed out, every field
        self._end_args = (until, pt, mt, self._last_sample)
        self._truth_now = None
        return mt

    def _render(
        self, frames: FrameRecords, f0: int, nf: int, faults: bool
    ) -> npt.NDArray[np.uint8] | None:
        """Turn the pending frames ``f0 .. nf-1`` (taken now; ``frames`` is
        ``_pend_frames``) into UART bytes (``_pend_bytes``) and return their fault bits
        (``faults``; else None).

        The ``_ahead`` pending frames from ``f0`` on have their bytes at the end of
        ``_pend_bytes`` already: when no fault touches any pending frame, every one is
        rendered at once (their bytes are sent as sampled; :meth:`_unrender_ahead` takes
        them back when a fault or a rewind changes what they would be), else only those taken
        now.
        """
        ahead = f0 + self._ahead  # first frame not rendered
        fault = np.zeros(nf - f0, np.uint8) if faults else None
        if nf > ahead:
            gyro = self._gyro
            n = len(frames)
            if ahead == f0:
                self._ahead_seq = gyro.faults.last_sent_seq
            every = gyro.faults.idle(int(frames.start_cycle[n - 1]) + 1)
            bc, bv, f = gyro.render(frames.take(slice(ahead, n if every else nf)))
            if not every and fault is not None:
                fault[ahead - f0 :] = f
            if bc.size:
                pc, pv = self._pend_bytes
                b0, self._b0 = self._b0, 0
                self._pend_bytes = (
                    (bc, bv)
                    if b0 == pc.size
                    else (np.concatenate((pc[b0:], bc)), np.concatenate((pv[b0:], bv)))
                )
            ahead = n if every else nf
        self._ahead = ahead - nf
        if self._ahead:
            self._ahead_seq = int(frames.sequence[nf - 1])
        return fault

    def _unrender_ahead(self) -> None:
        """Take back the bytes of the frames rendered ahead of the hand-out (a gyro fault or
        a rewind changes them): the gyro's state as if only the frames handed out had been
        rendered."""
        if self._ahead:
            k = self._ahead * FRAME_BYTES
            pc, pv = self._pend_bytes
            self._pend_bytes = (pc[:-k], pv[:-k])
            self._gyro.faults.last_sent_seq = self._ahead_seq
            self._ahead = 0

    def hand_out(self, until_cycle: int) -> Handout:
        """:meth:`advance` to ``until_cycle`` returning only what a board needs: the same run
        and state, without the frame records, glitch flags and end point of a chunk (the
        truth at the new cycle is computed when :attr:`truth_now` is read)."""
        self._compute_for(until_cycle)
        until = until_cycle
        pe, e0 = self._pend_edges, self._e0
        m = max(e0, int(pe["cycle"].searchsorted(until, "left")))
        self._e0 = m
        frames, f0 = self._pend_frames, self._f0
        nf = max(f0, int(frames.start_cycle.searchsorted(until, "left")))
        if nf > f0:
            self._render(frames, f0, nf, False)
            self._f0 = nf
        gc, gv = self._take_bytes(until)
        pt, t0 = self._pend_truth, self._t0
        mt = self._take_truth(until)
        self._cursor = until
        return Handout(
            pe["cycle"][e0:m], pe["line"][e0:m], pe["level"][e0:m], gc, gv,
            pt["cycle"][t0:mt], pt["x_c"][t0:mt], pt["y_c"][t0:mt], pt["x_r"][t0:mt],
            pt["y_r"][t0:mt], pt["heading"][t0:mt],
        )  # fmt: skip

    def _emit(self, until: int) -> WorldChunk:
        out_e, (bc, bv), out_t, now, fault = self._take(until)
        end = self.truth_now
        if now is None:
            now, fault = FrameRecords.empty(), np.zeros(0, np.uint8)
        return WorldChunk(
            start_cycle=self._cursor,
            end_cycle=until,
            edge_cycle=out_e["cycle"],
            edge_line=out_e["line"],
            edge_level=out_e["level"],
            edge_glitch=out_e["glitch"],
            gyro_cycle=bc,
            gyro_value=bv,
            truth_cycle=out_t["cycle"],
            truth_x_c_m=out_t["x_c"],
            truth_y_c_m=out_t["y_c"],
            truth_x_r_m=out_t["x_r"],
            truth_y_r_m=out_t["y_r"],
            truth_heading_rad=out_t["heading"],
            truth_travel_x_m=out_t["travel_x"],
            truth_travel_y_m=out_t["travel_y"],
            truth_counts_x=out_t["counts_x"],
            truth_counts_y=out_t["counts_y"],
            frame_sample_cycle=now.sample_cycle,
            frame_start_cycle=now.start_cycle,
            frame_sequence=now.sequence,
            frame_fault=fault,
            frame_true_dtheta_rad=now.true_dtheta_rad,
            end=end,
        )


def run_world(
    scenario: Scenario | str,
    profile: Profile | str = "ideal",
    seed: int = 0,
    duration_s: float | None = None,
    **kwargs: Any,
) -> WorldChunk:
    """One whole run as a single chunk (convenience over :class:`World`)."""
    return World(scenario, profile, seed, **kwargs).run(duration_s)
