"""The rig: the world, the MCU and the firmware joined, advanced window by window.

Time is one integer cycle count for the whole rig (``Rig.now``); each MCU power-up has its own
cycle 0 at the rig cycle it was switched on (``offset``). Per window ``[now, end)``:

1. the world is advanced to ``ceil_step(end + L)`` (``L`` = two gyro characters), so every
   gyro byte whose start bit lies before ``end`` is known (the MCU's idle-line detector needs
   it), and ``world.cycle`` is always ``ceil_step(now + L)``: a command or gyro fault given at
   rig cycle ``t`` takes effect at ``ceil_step(t + L)``, whatever the windows;
2. the MCU gets the encoder edges with cycles before ``end`` and the gyro bytes completing
   before ``end + L``;
3. the MCU runs to ``end``; what USART2 and CAN1 transmitted is drained into the output.

Host input goes straight into the MCU at the current cycle (``host_write``: bytes back to back
at the USART's character time from ``max(now, end of the previous host byte)``; ``host_can``:
a frame whose end of frame is one frame time after the bus is free), so calls between small
windows cost nothing. Windows only cut the work; outputs are the same bytes at the same
cycles for any window size (tested).

A halt of the MCU (``power_cut``, an IWDG reset) ends that power-up; the flash image is kept.
A watchdog reset powers the board on again at once; a power cut keeps it off until
``power_on`` (or the ``restart_at`` given with the cut). Power-on is aligned to the gyro's
sample grid (the firmware's tick is synchronised to the gyro, as a DSP-1760 slaved to TIM6 would
be): the new MCU starts at the first gyro sample instant at or after the requested cycle, with
the encoder lines at the levels they have then; gyro bytes whose start bit came before it are
not seen.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict
from typing import Any, Final

import numpy as np
import numpy.typing as npt

from firmware_model.firmware import BoardOptions, Firmware, Link
from firmware_model.mcu import (
    CanFrame,
    ClockTree,
    FlashLayout,
    Mcu,
    McuConfig,
    McuStats,
    frame_bits,
    seconds_to_cycles,
)
from firmware_model.rig._board_frame import POINTS
from firmware_model.rig._errors import RigError
from firmware_model.rig._factory import factory_flash_image, factory_values
from firmware_model.rig._output import RigOutput, RigStats, Truth, merge_stats
from firmware_model.rig._queue import TruthQueue
from firmware_model.rig._remote import RemoteWorld
from firmware_model.rig._setup import (
    DEFAULT_CALIBRATION,
    DEFAULT_DECODER,
    DEFAULT_LINK,
    DEFAULT_PROFILE,
    DEFAULT_SCENARIO,
    LINKS,
    BoardSetup,
)
from firmware_model.world import Profile, Scenario, World
from protocol.can import CAN_BY_NAME, DEFAULT_BASE_ID, tunnel_chunks
from protocol.framing import encode

I64 = npt.NDArray[np.int64]
U8 = npt.NDArray[np.uint8]
_EMPTY_I64 = np.zeros(0, np.int64)
_EMPTY_U8 = np.zeros(0, np.uint8)
_TUNNEL_TO_DEVICE = CAN_BY_NAME["tunnel_to_device"]
#: Windows without a command or release before the rig feeds the MCU ahead of the window.
_QUIET_WINDOWS: Final = 2
#: While the board runs, the encoder edges it has are cut off the rig's buffers every this
#: many seconds of rig time (not every window: a search and three slices a window at 1 ms);
#: :meth:`Rig._trim` cuts them before anything reads the buffers' head.
_TRIM_S: Final = 0.01


def clock_tree(hclk_hz: int) -> ClockTree:
    """The STM32F4 clock tree for ``hclk_hz``: the smallest APB prescalers that keep PCLK1 at
    or below 42 MHz and PCLK2 at or below 84 MHz (RM0090 / DS8626 limits)."""

    def div(limit: int) -> int:
        return next((d for d in (1, 2, 4, 8, 16) if hclk_hz // d <= limit), 16)

    return ClockTree(hclk_hz, div(42_000_000), div(84_000_000))


class Rig:
    """World + MCU + firmware, with the host side of the link.

    The board's own arguments (scenario to gyro_input) are those of :class:`BoardSetup`, with
    the same defaults as the ``opws`` command line; :meth:`from_setup` builds a rig from one.

    Args:
        scenario: world scenario (name, file or :class:`Scenario`).
        profile: error profile (name, file or :class:`Profile`).
        seed: seed of the world.
        link: where the board streams: ``serial`` (USART2) or ``can`` (CAN1).
        decoder: ``exti`` or ``timer`` (the factory value of ``encoder_mode``).
        calibration: ``true`` (the profile's truth) or ``identity`` (nominal configuration),
            programmed into flash at the factory.
        config: factory overrides by parameter name, in the parameter's unit (SI value,
            choice name, or integer), e.g. ``{"bias_time_ms": 200, "integration": "euler"}``.
        clock_hz: MCU clock (whole microseconds and 100 us world steps; the APB prescalers
            are the smallest that keep PCLK1 <= 42 MHz and PCLK2 <= 84 MHz).
        hardware: overrides of the world's nominal hardware.
        speed_mps: cruise speed of every line and arc of a named scenario.
        run: the world's run of this seed (``World``'s ``run``; default from the scenario and
            speed).
        flash: the flash image the board starts with (``Flash.image()`` bytes, e.g. a board's
            kept image, ``opws serve --flash``) instead of the factory programming.
        gyro_input: ``dma`` or ``rxne`` (firmware build option).
        window_s: the largest window the rig runs at once (s).
        feed_s: how far ahead of the window the MCU is given the encoder edges at most (s;
            0: window by window). A command or release withdraws the edges it changes.
            Outputs are the same for any value; feeding ahead lets the MCU's fast path plan
            many windows at once.
        fast: allow the MCU's EXTI fast path (results are identical).
        trace: record the MCU's trace (each power-up's own ``mcu.trace``).
        flash_timing: ``typical`` or ``max`` flash program/erase times.
        watchdog: the firmware starts the independent watchdog.
        world_process: compute the world ahead in a second process (:mod:`._remote`), for runs
            whose world nothing changes: the same outputs, and the truth handed out carries
            its ``truth.tum`` rows (:attr:`Truth.tum`: the factory configuration's reported
            point in the board's frame, formatted there); a command, release or gyro fault
            then raises :class:`RigError`. Call :meth:`close` at the end.

    Raises:
        ValueError: an unknown link, decoder, calibration or option.
        OpwsError: a bad scenario, profile, hardware field or configuration override, or a
            clock the firmware cannot run its peripherals at.
    """

    def __init__(
        self,
        scenario: Scenario | str = DEFAULT_SCENARIO,
        profile: Profile | str = DEFAULT_PROFILE,
        seed: int = 0,
        *,
        link: str = DEFAULT_LINK,
        decoder: str = DEFAULT_DECODER,
        calibration: str = DEFAULT_CALIBRATION,
        config: Mapping[str, int | float | str] | None = None,
        clock_hz: int = 168_000_000,
        hardware: Mapping[str, Any] | None = None,
        speed_mps: float | None = None,
        gyro_input: str = "dma",
        window_s: float = 0.01,
        feed_s: float = 0.1,
        fast: bool = True,
        trace: bool = False,
        flash_timing: str = "typical",
        watchdog: bool = True,
        run: int | None = None,
        flash: bytes | None = None,
        world_process: bool = False,
    ) -> None:
        if link not in LINKS:
            raise ValueError(f"link: expected serial or can, got {link!r}")
        if flash_timing not in ("typical", "max"):
            raise ValueError(f"flash_timing: expected typical or max, got {flash_timing!r}")
        world_args = (scenario, profile, seed, clock_hz, hardware, speed_mps, run)
        self.world = World(*world_args)
        self.clock_hz = clock_hz
        self.link = link
        self.decoder = decoder
        self.calibration = calibration
        self.options = BoardOptions(link=Link(link), gyro_input=gyro_input, watchdog=watchdog)  # type: ignore[arg-type]
        self.factory_config = factory_values(self.world, calibration, decoder, config)
        # Where the run's hand-out comes from: the world itself, or its copy in a process
        # (which also formats the truth.tum rows of the factory's reported point).
        self._remote = (
            RemoteWorld(self.world, world_args, POINTS[self.factory_config["pose_point"]])
            if world_process
            else None
        )
        self._source: World | RemoteWorld = self._remote or self.world
        layout = FlashLayout(timing=flash_timing)  # type: ignore[arg-type]
        self._mcu_config = McuConfig(
            clock=clock_tree(clock_hz), flash=layout, fast=fast, trace=trace
        )
        self._flash_image = factory_flash_image(self.factory_config, layout)
        if flash is not None:
            if len(flash) != len(self._flash_image):
                raise ValueError(
                    f"flash: expected an image of {len(self._flash_image)} bytes, got {len(flash)}"
                )
            self._flash_image = bytes(flash)
        self._window = seconds_to_cycles(window_s, clock_hz, "ceil")
        if self._window < 1:
            raise ValueError(f"window_s: expected a positive time, got {window_s!r}")
        if not feed_s >= 0:
            raise ValueError(f"feed_s: expected a time >= 0, got {feed_s!r}")
        self._feed_max = seconds_to_cycles(feed_s, clock_hz, "ceil")
        self._feed = 0  # how far ahead the next feed goes (grows window by window)
        self._trim_every = seconds_to_cycles(_TRIM_S, clock_hz, "ceil")
        self._trim_at = 0  # the next window ending at or after this cycle trims the buffers
        self._quiet = 0  # windows since the last withdrawal
        gyro_char = 10 * clock_hz // self.world.hardware.gyro_baud + 1
        self._lookahead = 2 * gyro_char
        # USART1's character time as the board sets it (BRR rounded half up, RM0090): a byte
        # whose start bit (completion - this) precedes a power-on is not received.
        tree = self._mcu_config.clock
        pclk2 = clock_hz // tree.apb2_div
        baud = self.options.gyro_baud
        self._usart1_char = 10 * ((2 * pclk2 + baud) // (2 * baud)) * tree.apb2_div
        self._step = self.world.step_cycles
        self._gyro_period = clock_hz // self.world.hardware.gyro_rate_hz
        self._now = 0
        # World inputs not yet consumed by the MCU (or discarded while it is off).
        self._e_cyc: I64 = _EMPTY_I64
        self._e_line: U8 = _EMPTY_U8
        self._e_lvl: U8 = _EMPTY_U8
        self._e_given = 0
        self._e_horizon = 0  # the edge buffers hold every world edge before this rig cycle
        self._stalls: dict[int, int] = {}  # encoder line -> rig cycle from which it is stalled
        self._given_until = 0  # the MCU has been given every edge before this rig cycle
        self._b_cyc: I64 = _EMPTY_I64
        self._b_val: U8 = _EMPTY_U8
        self._b_given = 0
        self._levels = 0
        self._truth = TruthQueue()
        self._last_truth: Truth | None = None  # the last truth handed out (not empty)
        # Outputs of the current advance() call.
        self._out_cyc: list[I64] = []
        self._out_data: list[bytes] = []
        self._out_can: list[tuple[int, CanFrame]] = []
        self._past_stats: list[McuStats] = []
        self._resets: list[tuple[int, str]] = []
        self._restart_after_cut: int | None = None
        self._power_on_at: int | None = None
        #: Host bytes / CAN frames sent while the board was off (lost).
        self.host_bytes_dropped = 0
        self.host_frames_dropped = 0
        self._mcu: Mcu | None = None
        self._fw: Firmware | None = None
        self._offset = 0
        self._feed_world(0)
        self._power_on(0)

    @classmethod
    def from_setup(cls, setup: BoardSetup, **engine: Any) -> Rig:
        """The rig of ``setup``; ``engine`` takes the other keyword arguments (``clock_hz``,
        ``window_s``, ``fast``, ``trace``, ``flash_timing``, ``watchdog``)."""
        return cls(
            setup.scenario,
            setup.profile,
            setup.seed,
            link=setup.link,
            decoder=setup.decoder,
            calibration=setup.calibration,
            config=setup.config,
            hardware=setup.hardware,
            speed_mps=setup.speed_mps,
            gyro_input=setup.gyro_input,
            **engine,
        )

    # ------------------------------------------------------------------ properties
    @property
    def now(self) -> int:
        """The rig's current cycle: everything before it has been simulated."""
        return self._now

    @property
    def time_s(self) -> float:
        """``now`` in seconds (for display; the rig itself counts cycles)."""
        return self._now / self.clock_hz

    @property
    def powered(self) -> bool:
        """The board is powered."""
        return self._mcu is not None

    @property
    def mcu(self) -> Mcu:
        """The MCU of the current power-up.

        Raises:
            RigError: the board is off.
        """
        if self._mcu is None:
            raise RigError("the board is powered off")
        return self._mcu

    @property
    def firmware(self) -> Firmware:
        """The firmware of the current power-up.

        Raises:
            RigError: the board is off.
        """
        if self._fw is None:
            raise RigError("the board is powered off")
        return self._fw

    @property
    def mcu_offset(self) -> int:
        """Rig cycle of the current MCU's cycle 0."""
        return self._offset

    def cycles(self, seconds: float | str, rounding: str | None = None) -> int:
        """A duration in rig cycles (raises on an inexact value unless ``rounding`` is named)."""
        return seconds_to_cycles(seconds, self.clock_hz, rounding)  # type: ignore[arg-type]

    # ------------------------------------------------------------------- advance
    def advance(self, until_cycle: int) -> RigOutput:
        """Run world and board up to ``until_cycle``; return what the board sent meanwhile.

        Raises:
            ValueError: ``until_cycle`` is before :attr:`now`.
        """
        if isinstance(until_cycle, bool) or not isinstance(until_cycle, int):
            raise ValueError(f"advance: expected an integer cycle, got {until_cycle!r}")
        if until_cycle < self._now:
            raise ValueError(f"advance: cycle {until_cycle} is before now ({self._now})")
        start = self._now
        while self._now < until_cycle:
            end = min(until_cycle, self._now + self._window)
            if self._mcu is None:
                on = self._power_on_at
                if on is not None and on <= self._now:
                    self._power_on(self._now)
                    continue
                if on is not None and on < end:
                    end = on
                self._feed_world(end)
                self._consume(end, track_levels=True)
                self._now = end
                continue
            self._feed_world(end)
            self._give(end)
            mcu = self._mcu
            mcu.run_until(end - self._offset)
            self._drain()
            if mcu.halted is not None:
                self._halt(self._offset + mcu.halt_cycle, mcu.halted)
                continue
            if end >= self._trim_at:
                self._consume(end)
                self._trim_at = end + self._trim_every
            else:  # (the gyro bytes still: a buffer left empty is not joined to the next)
                self._consume_bytes(end)
            self._now = end
        return self._output(start, until_cycle)

    def advance_s(self, seconds: float | str) -> RigOutput:
        """:meth:`advance` by a duration in seconds (rounded up to a whole cycle)."""
        return self.advance(self._now + self.cycles(seconds, "ceil"))

    def _feed_world(self, end: int) -> None:
        need = -(-(end + self._lookahead) // self._step) * self._step
        world = self._source
        if world.cycle >= need:
            return
        if self._remote is not None:
            c, rows = self._remote.hand_out(need)
        else:
            c, rows = self.world.hand_out(need), None
        self._take_edges(c.edge_cycle, c.edge_line, c.edge_level, need)
        if c.gyro_cycle.size:
            if self._b_cyc.size:
                self._b_cyc = np.concatenate((self._b_cyc, c.gyro_cycle))
                self._b_val = np.concatenate((self._b_val, c.gyro_value))
            else:  # (the world's arrays are never written again)
                self._b_cyc, self._b_val = c.gyro_cycle, c.gyro_value
        if c.truth_cycle.size:
            truth = (c.truth_cycle, c.truth_x_c_m, c.truth_y_c_m, c.truth_x_r_m, c.truth_y_r_m)
            self._truth.append((*truth, c.truth_heading_rad), rows)

    def _take_edges(self, cyc: I64, line: U8, lvl: U8, horizon: int) -> None:
        """Append the world's edges from ``_e_horizon`` on (``cyc`` holds every edge before
        ``horizon`` not taken yet, and maybe some taken already)."""
        h = self._e_horizon
        if not h:
            a = 0
        elif not cyc.size or cyc[-1] < h:  # all taken already (fed ahead of the windows)
            a = cyc.size
        else:
            a = int(cyc.searchsorted(h, "left"))
        if self._stalls and a < cyc.size:
            cyc, line, lvl = cyc[a:], line[a:], lvl[a:]
            a = 0
            keep = self._unstalled(cyc, line)
            cyc, line, lvl = cyc[keep], line[keep], lvl[keep]
        if a < cyc.size:
            self._e_cyc = np.concatenate((self._e_cyc, cyc[a:]))
            self._e_line = np.concatenate((self._e_line, line[a:]))
            self._e_lvl = np.concatenate((self._e_lvl, lvl[a:]))
        if horizon > self._e_horizon:
            self._e_horizon = horizon

    def _give(self, end: int) -> None:
        mcu = self._mcu
        assert mcu is not None
        off = self._offset
        if self._given_until < end:
            until = end
            if self._feed_max:
                self._quiet += 1
                if self._quiet > _QUIET_WINDOWS:
                    until = max(end, self._now + self._feed)
                    self._feed = min(self._feed_max, max(self._window, 2 * self._feed))
                if until > self._e_horizon:
                    self._take_edges(*self._source.peek_edges(until), until)
            k = int(self._e_cyc.searchsorted(until, "left"))
            if k > self._e_given:
                a = self._e_given
                mcu.gpio.schedule_edges(self._e_cyc[a:k] - off, self._e_line[a:k], self._e_lvl[a:k])
                self._e_given = k
            self._given_until = until
        k = int(self._b_cyc.searchsorted(end + self._lookahead, "left"))
        if k > self._b_given:
            a = self._b_given
            cyc = self._b_cyc[a:k]
            mcu.usart1.schedule_rx(cyc - off if off else cyc, self._b_val[a:k])
            self._b_given = k

    def _consume(self, before: int, *, track_levels: bool = False) -> None:
        """Forget the world inputs before ``before`` (the MCU has them, or the board is off and
        they are lost: then ``track_levels`` keeps the pin levels for the next power-on)."""
        k = int(self._e_cyc.searchsorted(before, "left"))
        if k:
            if track_levels:
                lines = self._e_line[:k]
                levels = self._e_lvl[:k]
                for line in range(4):
                    idx = np.flatnonzero(lines == line)
                    if idx.size:
                        bit = 1 << line
                        if levels[idx[-1]]:
                            self._levels |= bit
                        else:
                            self._levels &= ~bit
            self._e_cyc = self._e_cyc[k:]
            self._e_line = self._e_line[k:]
            self._e_lvl = self._e_lvl[k:]
            self._e_given = max(0, self._e_given - k)
        self._consume_bytes(before)

    def _consume_bytes(self, before: int) -> None:
        k = int(self._b_cyc.searchsorted(before, "left"))
        if k:
            self._b_cyc = self._b_cyc[k:]
            self._b_val = self._b_val[k:]
            self._b_given = max(0, self._b_given - k)

    def _trim(self) -> None:
        """Cut the inputs before :attr:`now` off the buffers (the MCU has them): what the
        per-window cut leaves for later (:data:`_TRIM_S`)."""
        self._consume(self._now)

    def _drain(self) -> None:
        mcu = self._mcu
        assert mcu is not None
        cyc, data = mcu.usart2.drain_tx()
        if data:
            off = self._offset
            self._out_cyc.append(cyc + off if off else cyc)  # (a new array each time)
            self._out_data.append(data)
        for t, f in mcu.can1.drain_tx():
            self._out_can.append((t + self._offset, f))

    def _output(self, start: int, end: int) -> RigOutput:
        parts = self._out_cyc
        cyc = (parts[0] if len(parts) == 1 else np.concatenate(parts)) if parts else _EMPTY_I64
        data = b"".join(self._out_data)
        can = self._out_can
        self._out_cyc, self._out_data, self._out_can = [], [], []
        truth = self._truth.take(end)
        if len(truth):
            self._last_truth = truth
        return RigOutput(start, end, cyc, data, can, truth)

    # --------------------------------------------------------------------- power
    def _align(self, cycle: int) -> int:
        p = self._gyro_period
        return -(-cycle // p) * p

    def _power_on(self, at: int) -> None:
        mcu = Mcu(self._mcu_config, flash_image=self._flash_image)
        mcu.gpio.set_levels(self._levels)
        self._mcu = mcu
        self._offset = at
        self._power_on_at = None
        self._e_given = 0
        self._given_until = at
        # Gyro bytes whose start bit came before power-on are not seen whole: drop them.
        k = int(self._b_cyc.searchsorted(at + self._usart1_char, "left"))
        self._b_cyc = self._b_cyc[k:]
        self._b_val = self._b_val[k:]
        self._b_given = 0
        self._host_free = at
        self._can_free = at
        self._fw = Firmware(mcu, self.options)

    def _halt(self, at: int, reason: str) -> None:
        mcu = self._mcu
        assert mcu is not None
        self._past_stats.append(mcu.stats())
        self._resets.append((at, reason))
        self._flash_image = mcu.flash.image()
        self._levels = mcu.gpio.idr & 0xF  # the pins as the MCU saw them at the halt cycle
        self._consume(at)
        self._e_given = 0
        self._given_until = at
        self._b_given = 0
        self._mcu = None
        self._fw = None
        self._now = at
        if reason == "power cut":
            restart, self._restart_after_cut = self._restart_after_cut, None
            self._power_on_at = None if restart is None else self._align(max(restart, at))
        else:  # a watchdog reset: the board starts again at once
            self._power_on_at = self._align(at)

    def power_cut(self, cycle: int, *, restart_at: int | None = None) -> None:
        """Cut the board's power at ``cycle`` (flash keeps its documented partial state).

        Args:
            cycle: rig cycle of the cut (not before :attr:`now`).
            restart_at: power on again at this cycle (aligned to the gyro grid); ``None``: stay
                off until :meth:`power_on`.

        Raises:
            RigError: the board is off.
            ScheduleError: ``cycle`` is in the past.
        """
        mcu = self.mcu
        mcu.power_cut(cycle - self._offset)
        self._restart_after_cut = restart_at

    def flash_contents(self) -> bytes:
        """The board's flash now (completed operations; the image kept while it is off)."""
        return self._mcu.flash.image() if self._mcu is not None else self._flash_image

    def power_off(self) -> bytes:
        """Cut the power now (an operation in progress keeps its documented partial state)
        and return the flash image it leaves; the board stays off."""
        if self._mcu is not None:
            self.power_cut(self._now)
            self.advance(self._now + 1)
        return self._flash_image

    def power_on(self, cycle: int | None = None) -> None:
        """Switch a board that is off on again at ``cycle`` (default: now), gyro-aligned.

        Raises:
            RigError: the board is powered.
        """
        if self._mcu is not None:
            raise RigError("power_on: the board is already powered")
        self._power_on_at = self._align(max(self._now, self._now if cycle is None else cycle))

    # ---------------------------------------------------------------- host side
    def host_write(self, data: bytes | bytearray) -> bool:
        """Send bytes to USART2 RX from now on, back to back at the USART's character time.

        Returns:
            False (and the bytes are lost) when the board is off.
        """
        if not data:
            return True
        mcu = self._mcu
        if mcu is None:
            self.host_bytes_dropped += len(data)
            return False
        char = mcu.usart2.char_cycles
        start = max(self._now, self._host_free)
        cycles = start + char * np.arange(1, len(data) + 1, dtype=np.int64)
        mcu.usart2.schedule_rx(cycles - self._offset, np.frombuffer(bytes(data), np.uint8))
        self._host_free = int(cycles[-1])
        return True

    def host_backlog_s(self) -> float:
        """Simulated time until everything the host has sent so far has reached the board, s
        (bytes queue at the USART's character time, frames at the bus's frame time). A bench
        keeps it bounded by reading its port only while it is short (back-pressure)."""
        if self._mcu is None:
            return 0.0
        return max(0, self._host_free - self._now, self._can_free - self._now) / self.clock_hz

    def host_can(self, can_id: int, data: bytes | bytearray, *, extended: bool = False) -> bool:
        """Put one frame on the CAN bus from now on; it arrives at its end of frame.

        Returns:
            False (and the frame is lost) when the board is off.
        """
        frame = CanFrame(can_id, bytes(data), extended)
        mcu = self._mcu
        if mcu is None:
            self.host_frames_dropped += 1
            return False
        bit = mcu.can1.bit_cycles
        start = max(self._now, self._can_free)
        eof = start + frame_bits(frame) * bit
        mcu.can1.inject(eof - self._offset, frame)
        self._can_free = eof + 3 * bit
        return True

    def host_send(self, stream: bytes) -> bool:
        """Send serial-framed bytes on the board's link (CAN: cut into tunnel frames)."""
        if self.link == "serial":
            return self.host_write(stream)
        base = self._fw.can_base_id if self._fw is not None else DEFAULT_BASE_ID
        can_id = _TUNNEL_TO_DEVICE.can_id(base)
        ok = True
        for chunk in tunnel_chunks(stream):
            ok = self.host_can(can_id, chunk) and ok
        return ok

    def request(
        self, name: str, fields: Mapping[str, int | float] | None = None, seq: int = 0
    ) -> bool:
        """Encode a request (SI field values) and send it on the board's link."""
        return self.host_send(encode(name, fields or {}, seq))

    # -------------------------------------------------------------------- world
    def command(self, vx_mps: float, vy_mps: float, omega_radps: float) -> None:
        """Drive the base (body velocity of O_C) from ``ceil_step(now + L)`` on."""
        if self._remote is not None:
            self._remote.refuse("command")
        self.world.command(vx_mps, vy_mps, omega_radps)
        self._withdraw(self.world.step_boundary)

    def release(self) -> None:
        """Hand the base back to the scenario."""
        if self._remote is not None:
            self._remote.refuse("release")
        self.world.release()
        self._withdraw(self.world.step_boundary)

    def _withdraw(self, at: int) -> None:
        """The world's future changed from rig cycle ``at`` on (``ceil_step(now + L)``):
        withdraw the edges from there on, given ahead to the MCU or held for it."""
        self._trim()
        self._quiet = 0
        self._feed = 0
        if self._e_horizon <= at:
            return
        self._take_back(at)
        k = int(self._e_cyc.searchsorted(at, "left"))
        self._e_cyc, self._e_line, self._e_lvl = self._e_cyc[:k], self._e_line[:k], self._e_lvl[:k]
        self._e_horizon = at

    def _take_back(self, at: int) -> None:
        """The MCU forgets the edges it was given from rig cycle ``at`` on (given ahead of its
        windows); those still held in the edge buffers are given to it again, in order."""
        if self._given_until > at:
            self._e_given = min(self._e_given, int(self._e_cyc.searchsorted(at, "left")))
            self._given_until = at
            if self._mcu is not None:
                self._mcu.gpio.retract_edges(at - self._offset)

    def inject_encoder_glitch(self, wheel: str, at_cycle: int, width_cycles: int = 336) -> None:
        """Both channels of a wheel's encoder flip at once at ``at_cycle`` and back
        ``width_cycles`` later (2 us at 168 MHz): two illegal A/B transitions, as noise on the
        cable or a lost edge makes them. The firmware must count them and flag ENC_X_FAULT or
        ENC_Y_FAULT; the wheel's count is left as it was. Meant for a wheel at rest (an edge
        of its own inside the glitch would be misread, as on a real board).

        Raises:
            ValueError: an unknown wheel, or ``at_cycle`` not after :attr:`now`.
        """
        if wheel not in ("x", "y"):
            raise ValueError(f"wheel: expected x or y, got {wheel!r}")
        if at_cycle <= self._now or width_cycles < 1:
            raise ValueError("at_cycle must be after now, width_cycles at least 1")
        mcu = self._mcu
        if mcu is None:
            return
        self._trim()
        lines = (0, 1) if wheel == "x" else (2, 3)
        ends = (at_cycle, at_cycle + width_cycles)
        self._feed_world(ends[1])
        # A quiet wheel is fed ahead: edges past the glitch go back, to be given again merged
        # with it, in time order.
        self._take_back(at_cycle)
        cyc, line, lvl = [], [], []
        for pin in lines:
            # The pin's level at the glitch: the last world edge before it, else what the MCU
            # has been given.
            mine = np.flatnonzero((self._e_line == pin) & (self._e_cyc < at_cycle))
            if mine.size:
                level = int(self._e_lvl[mine[-1]])
            else:
                idr = mcu.gpio.idr_at(np.array([at_cycle - self._offset], np.int64))
                level = int(idr[0]) >> pin & 1
            cyc += list(ends)
            line += [pin, pin]
            lvl += [1 - level, level]
        order = np.argsort(np.asarray(cyc, np.int64), kind="stable")
        add_c = np.asarray(cyc, np.int64)[order]
        add_l = np.asarray(line, np.uint8)[order]
        add_v = np.asarray(lvl, np.uint8)[order]
        merged_c = np.concatenate((self._e_cyc, add_c))
        keys = np.argsort(merged_c, kind="stable")
        self._e_cyc = merged_c[keys]
        self._e_line = np.concatenate((self._e_line, add_l))[keys]
        self._e_lvl = np.concatenate((self._e_lvl, add_v))[keys]

    def _unstalled(self, cyc: I64, line: U8) -> npt.NDArray[np.bool_]:
        """Which of these edges a stalled wheel still gives (those before its stall)."""
        keep = np.ones(cyc.size, dtype=bool)
        for pin, since in self._stalls.items():
            keep &= ~((line == pin) & (cyc >= since))
        return keep

    def inject_encoder_stall(self, wheel: str, at_cycle: int) -> None:
        """A wheel's shaft stops at ``at_cycle`` for good (a seized bearing, a wheel off the
        floor, a cut encoder cable): its encoder gives no edge from then on, whatever the world
        does. The firmware's stall check must flag ENC_X_FAULT or ENC_Y_FAULT once the robot
        turns (docs/firmware.md, "Encoder faults: a stalled wheel").

        Raises:
            ValueError: an unknown wheel, or ``at_cycle`` not after :attr:`now`.
        """
        if wheel not in ("x", "y"):
            raise ValueError(f"wheel: expected x or y, got {wheel!r}")
        if at_cycle <= self._now:
            raise ValueError("at_cycle must be after now")
        self._trim()
        for pin in (0, 1) if wheel == "x" else (2, 3):
            self._stalls[pin] = min(at_cycle, self._stalls.get(pin, at_cycle))
        # Edges past the stall given ahead to the MCU go back; the other wheel's are given again.
        self._take_back(at_cycle)
        keep = self._unstalled(self._e_cyc, self._e_line)
        self._e_cyc, self._e_line, self._e_lvl = (
            self._e_cyc[keep],
            self._e_line[keep],
            self._e_lvl[keep],
        )

    def inject_gyro_fault(self, kind: str, count: int = 1) -> None:
        """Fault the gyro (``crc``, ``drop``, ``stuck``, ``status``, ``stop``, ``resume``)."""
        if self._remote is not None:
            self._remote.refuse("inject_gyro_fault")
        self.world.inject_gyro_fault(kind, count)

    def close(self) -> None:
        """Stop the world's process (``world_process``); nothing else needs closing."""
        if self._remote is not None:
            self._remote.close()

    # -------------------------------------------------------------- accessors
    def truth_now(self) -> Truth:
        """The last ground-truth sample handed out (at or before :attr:`now`)."""
        last = self._last_truth
        return Truth.empty() if last is None else last.select(len(last) - 1, len(last))

    def stats(self) -> RigStats:
        """MCU statistics of the whole run (every power-up)."""
        parts = list(self._past_stats)
        if self._mcu is not None:
            parts.append(self._mcu.stats())
        return merge_stats(parts, self._resets)

    def firmware_counters(self) -> dict[str, Any]:
        """The firmware's counters since its last boot (empty while the board is off)."""
        fw = self._fw
        if fw is None:
            return {}
        bias = fw.core.bias()
        return {
            "state": fw.state.name,
            "status": fw.status_word(),
            "reboots": fw.reboots,
            "device": fw.counters.as_dict(),
            "gyro": fw.rx.counters.as_dict(),
            "gyro_rxne_overruns": fw.gyro_input.overruns,
            "encoders": fw.encoder_counters(),
            "serial_parser": fw.serial_parser.counters.as_dict(),
            "can_parser": fw.can_parser.counters.as_dict(),
            "serial_tx": asdict(fw.serial_tx.counters),
            "can_tx": asdict(fw.can_tx.counters),
            "store": asdict(fw.store.counters),
            "bias": {
                "state": bias.state.name,
                "steps_done": bias.steps_done,
                "steps_total": bias.steps_total,
                "restarts": bias.restarts,
                "bias_nradps": bias.bias_nradps,
            },
        }
