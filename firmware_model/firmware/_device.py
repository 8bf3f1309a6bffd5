"""The positioning firmware on the MCU: boot, state machine, handlers, stream, commands.

All work runs in prioritised interrupt handlers; between them the CPU sleeps in WFI (the MCU
model's thread mode). Handlers, highest priority first (``_board``):

========================  ====  ==========================================================
handler                   prio  job
========================  ====  ==========================================================
EXTI0..3                  0     encoder edge -> x4 state machine (EXTI mode only)
USART1, DMA2_Stream2      1     gyro bytes -> frame parser -> accepted yaw deltas
TIM6                      2     latch both counters, ΔT step, status word, stream group
USART2                    3     host request byte -> request parser (serial link)
CAN1_RX0                  4     tunnel frame -> request parser (CAN link)
DMA1_Stream6, CAN1_TX     5     transmit refill (only while data waits)
FLASH                     6     configuration save state machine
PendSV                    15    requests (replies), watchdog reload
========================  ====  ==========================================================

**Pairing counts with the gyro.** The tick at ``t_k`` latches both counters; the gyro frame
sampled at ``t_k`` (the DSP-1760 is synchronised to the tick) covers ``(t_k-1, t_k]`` but
arrives 0.39 ms (36 bytes at 921 600 baud) plus the gyro's latency later. So the step for
``(t_k-1, t_k]`` runs at the next tick, with the counts latched at ``t_k`` and the frames
accepted during ``(t_k, t_k+1]``: counts and rotation cover the same interval (exact when
latency + frame time < ΔT), and the pose carries ``t_us`` = ``t_k``, the latch instant. The
price is one ΔT of output latency.

**States** (status bits 0-1): BOOT from reset until the first valid gyro frame (FAULT if none
comes within ``BOOT_GYRO_WAIT_MS``), then BIAS_ESTIMATION while the core averages the still
gyro (``bias_time_ms``; skipped when 0), then READY; FAULT whenever GYRO_TIMEOUT is set (no
valid frame for ``gyro_timeout_ms``), back to READY (or BIAS_ESTIMATION) with the next frame.
Poses stream in every state; requests are answered in every state.

**Device time** is DWT_CYCCNT extended to 64 bits by the tick (it wraps every 25.6 s at 168 MHz),
counted from the boot, in microseconds: ``(cycles - boot_cycle) // (hclk / 1 MHz)``.

**Restart** (``reset REBOOT``): after the ACK has left the link, the tick handler re-runs the
boot code in place: the configuration is read from flash again (boot parameters take effect),
every peripheral is set up again, counters and the pose start afresh; TIM6 keeps running so
that its tick stays aligned with the gyro's sample clock. A power cut or watchdog reset is a
real reset: the rig builds a new MCU with the flash kept.
"""

from __future__ import annotations

from collections import deque
from dataclasses import asdict, dataclass
from typing import Final

from firmware_model.firmware import _commands
from firmware_model.firmware._board import (
    BOOT_GYRO_WAIT_MS,
    HOUSEKEEPING_TICKS,
    IWDG_PR,
    IWDG_RLR,
    PRIO_CAN_RX,
    PRIO_FLASH,
    PRIO_HOST_RX,
    PRIO_PENDSV,
    PRIO_TICK,
    PRIO_TX,
    REQUEST_QUEUE,
    BoardOptions,
    Link,
)
from firmware_model.firmware._commands import Identity
from firmware_model.firmware._config import OdometryConfig
from firmware_model.firmware._devcosts import HOST_RX, PENDSV, TICK, TX, serial_frame_cycles
from firmware_model.firmware._errors import FirmwareError
from firmware_model.firmware._gyro import GyroReceiver
from firmware_model.firmware._inputs import ExtiEncoders, GyroInput, TimerEncoders
from firmware_model.firmware._intmath import INT32_MAX, INT32_MIN, MASK16, MASK32
from firmware_model.firmware._odometry import FixedOdometry
from firmware_model.firmware._reqparser import RawFrame, RequestParser
from firmware_model.firmware._store import ConfigStore
from firmware_model.firmware._txlink import CanTx, SerialTx
from firmware_model.firmware._wire import (
    MM_CLAMP_HI_UM,
    MM_CLAMP_LO_UM,
    OFF_POSE_A,
    OFF_POSE_B,
    OFF_POSE_C,
    OFF_POSE_SYNC,
    OFF_RAW_COUNTS,
    OFF_RAW_ENC,
    OFF_RAW_GYRO,
    OFF_TUNNEL_TO_DEVICE,
    OFF_TUNNEL_TO_HOST,
    OFF_VELOCITY,
    POSE,
    RAW,
    VELOCITY,
    can_pose_frames,
    can_pose_sync,
    can_raw,
    can_raw_counts,
    can_velocity,
    frame,
    pose_frame,
    raw_frame,
    velocity_frame,
)
from firmware_model.mcu import (
    CR1_RE,
    CR1_RXNEIE,
    CR1_TE,
    CR1_UE,
    CR3_DMAT,
    IER_FMPIE0,
    KR_RELOAD,
    KR_START,
    KR_UNLOCK,
    RF0R_FMP0,
    RF0R_RFOM0,
    CanFrame,
    Irq,
    Mcu,
)
from protocol.can import needs_sync
from protocol.catalogue import (
    PARAMS_BY_ID,
    PARAMS_BY_NAME,
    DeviceState,
    Param,
    StatusFlag,
    StreamContent,
)

_ID: Final = {p.name: p.id for p in PARAMS_BY_NAME.values()}
#: Parameters the odometry core derives its constants from (a change reconfigures it), in
#: catalogue order.
CORE_PARAMS: Final = (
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
_BOOT_PARAMS: Final = tuple(p.id for p in PARAMS_BY_NAME.values() if p.at_boot)
_FRAME_COST: Final = {
    POSE.type_id: int(TICK.pose_frame),
    VELOCITY.type_id: int(TICK.velocity_frame),
    RAW.type_id: int(TICK.raw_frame),
}
_ENC_FLAGS: Final = (int(StatusFlag.ENC_X_FAULT), int(StatusFlag.ENC_Y_FAULT))
_GYRO_TIMEOUT: Final = int(StatusFlag.GYRO_TIMEOUT)
_BOOT: Final = int(DeviceState.BOOT)
_FAULT: Final = int(DeviceState.FAULT)
_BIAS: Final = int(DeviceState.BIAS_ESTIMATION)
_READY: Final = int(DeviceState.READY)
_CONFIG_DEFAULTS: Final = int(StatusFlag.CONFIG_DEFAULTS)
_CONFIG_UNSAVED: Final = int(StatusFlag.CONFIG_UNSAVED)
_TX_OVERFLOW: Final = int(StatusFlag.TX_OVERFLOW)
_CLAMPED: Final = int(StatusFlag.VALUE_CLAMPED)
_TICK_ENTRY: Final = int(TICK.entry)
_TICK_EXTI: Final = int(TICK.entry) + int(TICK.latch_exti)
_LATCH_TIMER: Final = int(TICK.latch_timer)
_STREAM_BASE: Final = int(TICK.status) + int(TICK.enc_faults) + int(TICK.room_check)
_KICK: Final = int(TX.kick)
_CLEAR_LATCHED: Final = int(TICK.clear_latched)
_POSE_FRAME_COST: Final = _FRAME_COST[POSE.type_id]
#: A value streamed as int32 that sits at one of these was clamped to it (SSAT #32).
_I32_LIMITS: Final = (INT32_MAX, INT32_MIN)
_SERIAL: Final = Link.SERIAL  # (an enum class attribute costs a lookup per tick)
_VELOCITY: Final = int(StreamContent.VELOCITY)
_RAW: Final = int(StreamContent.RAW)


def _clamped_mm(value_um: int) -> bool:
    """Whether a um/s (urad/s) value is clamped on its way to a CAN int16 of mm/s (mrad/s)."""
    return value_um < MM_CLAMP_LO_UM or value_um >= MM_CLAMP_HI_UM


@dataclass
class DeviceCounters:
    """What the firmware counted since its last boot.

    Attributes:
        ticks: TIM6 ticks handled.
        steps: dead-reckoning steps run.
        poses_scheduled: poses the stream scheduled (pose_seq of the next one).
        poses_queued: poses handed to the transmitter.
        poses_dropped: poses dropped with their group (TX_OVERFLOW).
        requests: request frames handled.
        nacks: NACKs sent.
        not_requests: frames of device-to-host types received (dropped).
        bad_version: frames of another major version received (dropped).
        request_overflow: request frames dropped because the request queue was full.
        replies_dropped: replies that found no room in the transmitter.
        can_foreign: CAN frames received that are not our tunnel (filtered, so 0).
    """

    ticks: int = 0
    steps: int = 0
    poses_scheduled: int = 0
    poses_queued: int = 0
    poses_dropped: int = 0
    requests: int = 0
    nacks: int = 0
    not_requests: int = 0
    bad_version: int = 0
    request_overflow: int = 0
    replies_dropped: int = 0
    can_foreign: int = 0

    def as_dict(self) -> dict[str, int]:
        return asdict(self)


class Firmware:
    """The positioning firmware, installed on an :class:`~firmware_model.mcu.Mcu`.

    Construction is the reset handler: it reads the configuration from flash, sets up every
    peripheral and handler and starts the tick; from then on everything happens in the
    handlers as the MCU runs.

    Args:
        mcu: the MCU (fresh, or restarted with its flash image after a power cut).
        options: build-time options (link for the stream, gyro input path, ...).

    Raises:
        FirmwareError: the clock does not give whole microseconds (hclk must be a multiple
            of 1 MHz, and the TIM6 clock too).
    """

    def __init__(self, mcu: Mcu, options: BoardOptions | None = None) -> None:
        self.mcu = mcu
        self.options = options or BoardOptions()
        hz = mcu.clock.hclk_hz
        tim_hz = hz // mcu.clock.timer_div(1)
        if hz % 1_000_000 or tim_hz % 1_000_000:
            raise FirmwareError(f"clock {hz} Hz: the firmware needs whole microseconds")
        self.cycles_per_us = hz // 1_000_000
        self._tim6_psc = tim_hz // 1_000_000 - 1
        self._cyc_hi = 0
        self._cyc_lo = 0
        self.reboots = 0
        self._encoders: ExtiEncoders | TimerEncoders | None = None
        self._boot()

    # ------------------------------------------------------------------ boot
    def _boot(self) -> None:
        mcu = self.mcu
        opts = self.options
        self.boot_cycle = self._cyccnt64()
        self.store = ConfigStore(mcu)
        ram = self.store.ram
        self._boot_values = {pid: ram[pid] for pid in _BOOT_PARAMS}
        self.step_us = ram[_ID["step_us"]]
        self.encoder_mode = ram[_ID["encoder_mode"]]
        self.can_base_id = ram[_ID["can_base_id"]]
        self.core = FixedOdometry(OdometryConfig.from_raw(self._effective()))
        self.rx = GyroReceiver(sink=self.core.add_gyro_delta)
        self.counters = DeviceCounters()
        # Encoders: the mode chosen by encoder_mode, the other one switched off.
        if self._encoders is not None:
            self._encoders.uninstall()
        if self.encoder_mode == 0:
            self._encoders = ExtiEncoders(mcu)
            self._encoders.install()
        else:
            self._encoders = TimerEncoders(mcu, opts.timer_filter)
        self._exti = self._encoders if isinstance(self._encoders, ExtiEncoders) else None
        self.gyro_input = GyroInput(mcu, self.rx, opts.gyro_input, opts.gyro_baud)
        # Host serial link.
        u2 = mcu.usart2
        u2.cr1 = 0
        u2.set_baud(opts.host_baud)
        u2.cr3 = CR3_DMAT
        u2.cr1 = CR1_UE | CR1_TE | CR1_RE | CR1_RXNEIE
        self.serial_parser = RequestParser()
        self.serial_tx = SerialTx(mcu)
        mcu.nvic.set_handler(Irq.USART2, self._on_host_byte, PRIO_HOST_RX)
        mcu.nvic.set_handler(Irq.DMA1_STREAM6, self.serial_tx.on_dma_irq, PRIO_TX)
        # CAN link: only our tunnel identifier passes the filter.
        can = mcu.can1
        try:
            can.set_bitrate(opts.can_bitrate)
            mcu.usart1.set_baud(opts.gyro_baud)
            mcu.usart2.set_baud(opts.host_baud)
        except ValueError as err:
            raise FirmwareError(f"board clock {mcu.clock.hclk_hz} Hz: {err}") from err
        can.txfp = False
        can.set_filters([(self.can_base_id + OFF_TUNNEL_TO_DEVICE, 0x7FF, False)])
        can.ier = IER_FMPIE0
        self.can_parser = RequestParser()
        self.can_tx = CanTx(mcu, self.can_base_id)
        mcu.nvic.set_handler(Irq.CAN1_RX0, self._on_can_rx, PRIO_CAN_RX)
        mcu.nvic.set_handler(Irq.CAN1_TX, self.can_tx.on_tx_irq, PRIO_TX)
        # Flash and the background handler.
        mcu.nvic.set_handler(Irq.FLASH, self.store.on_flash_irq, PRIO_FLASH)
        mcu.nvic.set_handler(Irq.PENDSV, self._on_pendsv, PRIO_PENDSV)
        # State.
        self.pose_seq = 0
        self._last_sync_t: int | None = None  # t_us of the last CAN group led by pose_sync
        self._tx_seq = {Link.SERIAL: 0, Link.CAN: 0}
        self._latch = (*self._encoder_counts(), 0)
        self._booting = True
        self._boot_ticks_max = -(-BOOT_GYRO_WAIT_MS * 1000 // self.step_us)
        self._enc_ref = self._illegal_counts()
        self._tx_overflow = False
        self._requests: deque[tuple[Link, RawFrame]] = deque()
        self._housekeeping = False
        self._reboot_link: Link | None = None
        self._stream_divider = ram[_ID["stream_divider"]]
        self._stream_content = ram[_ID["stream_content"]]
        # The tick: TIM6 at 1 MHz counts, period step_us; on a restart it keeps running and
        # takes the new period from its next update (its phase is kept).
        tim6 = mcu.tim6
        tim6.configure(self._tim6_psc, self.step_us - 1)
        tim6.dier = 1
        mcu.nvic.set_handler(Irq.TIM6_DAC, self._on_tick, PRIO_TICK)
        if not self.reboots:
            tim6.start()
        if opts.watchdog and not mcu.iwdg.running:
            mcu.iwdg.kr = KR_UNLOCK
            mcu.iwdg.pr = IWDG_PR
            mcu.iwdg.rlr = IWDG_RLR
            mcu.iwdg.kr = KR_START

    def _effective(self) -> dict[int, int]:
        """The RAM configuration with the boot parameters as they were at boot."""
        values = dict(self.store.ram)
        values.update(self._boot_values)
        return values

    def _cyccnt64(self) -> int:
        """DWT_CYCCNT (32 bits) extended to 64 bits (called at least every 25 s)."""
        c = self.mcu.now & MASK32
        if c < self._cyc_lo:
            self._cyc_hi += 1
        self._cyc_lo = c
        return self._cyc_hi << 32 | c

    def uptime_us(self) -> int:
        """Device time since the boot, us."""
        return (self._cyccnt64() - self.boot_cycle) // self.cycles_per_us

    def _encoder_counts(self) -> tuple[int, int]:
        enc = self._encoders
        if isinstance(enc, ExtiEncoders):
            return enc.counts()
        assert enc is not None
        return enc.unwrappers[0].count, enc.unwrappers[1].count

    def encoder_counters(self) -> dict[str, object]:
        """The encoder counters by axis: ``{"count_jumps": [x, y], "stalls": [x, y], "x":
        {...}, "y": {...}}`` (``stalls``: times the stall check found a wheel stalled), each
        axis with its ``count`` and, in EXTI mode, its ``illegal`` transitions and ``still``
        (edges that did not move the count)."""
        out: dict[str, object] = {
            "count_jumps": list(self.core.count_jumps),
            "stalls": list(self.core.stalls),
        }
        if self._exti is not None:
            for axis, dec in zip("xy", self._exti.decoders, strict=True):
                out[axis] = {"count": dec.count, "illegal": dec.illegal, "still": dec.still}
        else:
            raw = self.core.raw_totals()
            out["x"] = {"count": raw.count_x}
            out["y"] = {"count": raw.count_y}
        return out

    def _illegal_counts(self) -> tuple[int, int]:
        if self._exti is None:
            return (0, 0)
        d = self._exti.decoders
        return (d[0].illegal, d[1].illegal)

    # ----------------------------------------------------------------- state
    def _state_bits(self, core_flags: int) -> int:
        """Status bits 0-1 (the device state) for the core's current flags."""
        if self._booting:
            return _FAULT if self.counters.ticks >= self._boot_ticks_max else _BOOT
        if core_flags & _GYRO_TIMEOUT:
            return _FAULT
        return _BIAS if self.core.estimating else _READY

    @property
    def state(self) -> DeviceState:
        """The device state (status bits 0-1)."""
        return DeviceState(self._state_bits(self.core.flags()))

    def status_word(self) -> int:
        """The status word as the next pose would carry it (nothing is cleared)."""
        core_flags = self.core.flags()
        state = self._state_bits(core_flags)
        bits = state | core_flags | self.rx.flags()
        exti = self._exti
        if exti is not None:
            ref = self._enc_ref
            dx, dy = exti.decoders
            if dx.illegal != ref[0]:
                bits |= _ENC_FLAGS[0]
            if dy.illegal != ref[1]:
                bits |= _ENC_FLAGS[1]
        store = self.store
        if store.defaults:
            bits |= _CONFIG_DEFAULTS
        if store.ram != store.saved:
            bits |= _CONFIG_UNSAVED
        if self._tx_overflow:
            bits |= _TX_OVERFLOW
        return bits & MASK16

    def _clear_latched(self) -> None:
        self.core.clear_latched()
        self.rx.clear_latched()
        self._enc_ref = self._illegal_counts()
        self._tx_overflow = False

    # ------------------------------------------ what the command handler uses (CommandTarget)
    def identity(self) -> Identity:
        """Device id, core clock and ΔT, as ``info`` reports them."""
        return Identity(self.options.device_id, self.mcu.clock.hclk_hz, self.step_us)

    def set_pose(self, x_um: int, y_um: int, heading_ba32: int) -> None:
        """Set the reported point's pose from the next step on (``set_pose``)."""
        self.core.set_pose(x_um, y_um, heading_ba32)

    def reset_pose(self) -> None:
        """Zero the pose (``reset POSE``)."""
        self.core.reset_pose()

    def config_changed(self, param: Param) -> int:
        """``param``'s RAM value changed: effective now unless it waits for the boot; cycles."""
        if param.at_boot:
            return 0
        return self._apply_config(core=param.name in CORE_PARAMS)

    def load_defaults(self) -> int:
        """Every parameter's default into RAM, effective at once (``reset DEFAULTS``); cycles."""
        self.store.ram = {p.id: p.default for p in PARAMS_BY_ID.values()}
        return self._apply_config(core=True)

    def _apply_config(self, *, core: bool) -> int:
        """Make the RAM configuration effective (boot parameters excepted); cycles."""
        ram = self.store.ram
        self._stream_divider = ram[_ID["stream_divider"]]
        self._stream_content = ram[_ID["stream_content"]]
        if not core:
            return 0
        self.core.configure(OdometryConfig.from_raw(self._effective()))
        return int(PENDSV.derive)

    def restart_bias(self) -> None:
        """Start a new gyro bias estimation (``reset BIAS``); during BOOT it starts anyway
        with the first gyro frame."""
        if not self._booting:
            self.core.start_bias_estimation()

    def request_reboot(self, link: Link) -> None:
        """Restart once the link has sent everything queued (the ACK of the request)."""
        self._reboot_link = link

    # --------------------------------------------------------------- the tick
    def _on_tick(self) -> int:
        mcu = self.mcu
        mcu.tim6.sr = 0
        now = self._cyccnt64()
        enc = self._encoders
        if isinstance(enc, ExtiEncoders):
            cx, cy = enc.counts()
            cycles = _TICK_EXTI
        else:
            cycles = _TICK_ENTRY
            assert enc is not None
            c, cx, cy = enc.latch()
            cycles += _LATCH_TIMER + c
        t_us = (now - self.boot_cycle) // self.cycles_per_us
        prev = self._latch
        self._latch = (cx, cy, t_us)
        counters = self.counters
        counters.ticks += 1
        if self._reboot_link is not None:
            tx = self.serial_tx if self._reboot_link is Link.SERIAL else self.can_tx
            if tx.idle():
                self.reboots += 1
                self._boot()
                return cycles + int(TICK.reboot)
        if self._booting and self.rx.counters.frames_ok:
            self._booting = False
            if self.core.derived.bias_steps:
                self.core.start_bias_estimation()
            cycles += int(TICK.boot_leave)
        cycles += self.core.step(prev[0], prev[1])
        counters.steps += 1
        if counters.ticks % HOUSEKEEPING_TICKS == 0:
            self._housekeeping = True
            mcu.nvic.set_pending(Irq.PENDSV)
            cycles += int(TICK.housekeeping)
        div = self._stream_divider
        if div and self._reboot_link is None and counters.steps % div == 0:
            cycles += self._stream(prev[2])
        return cycles

    def _stream(self, t_us: int) -> int:
        """Schedule one pose (and its velocity / raw) for ``t_us``; cycles."""
        status = self.status_word()
        seq = self.pose_seq & MASK32
        self.pose_seq += 1
        self.counters.poses_scheduled += 1
        x_um, y_um, heading = self.core.pose_raw()
        if x_um in _I32_LIMITS or y_um in _I32_LIMITS:  # clamped to int32 (SSAT #32)
            status |= _CLAMPED
        pose = (seq, t_us & MASK32, status, x_um, y_um, heading)
        if self.options.link is _SERIAL:
            cycles, queued = self._stream_serial(pose)
        else:
            cycles, queued = self._stream_can(pose)
        if not queued:
            return _STREAM_BASE + cycles + self._dropped()
        self.counters.poses_queued += 1
        self._clear_latched()
        return _STREAM_BASE + cycles + _CLEAR_LATCHED

    def _stream_serial(self, pose: tuple[int, int, int, int, int, int]) -> tuple[int, bool]:
        """The group's frames into the serial ring, the TX DMA started at the end of the
        tick: (cycles, whether the group was queued). ``pose``: pose_seq, t_us (32 bits),
        status, x_um, y_um, heading_ba32."""
        content = self._stream_content
        fseq = self._tx_seq[_SERIAL]
        if content & (_VELOCITY | _RAW):
            data, frames, cycles = self._serial_group(content, fseq, pose)
        else:
            seq, t32, status, x_um, y_um, heading = pose  # (a direct call, not through *)
            data = pose_frame(fseq, seq, t32, status, x_um, y_um, heading)
            frames, cycles = 1, _POSE_FRAME_COST
        tx = self.serial_tx
        if not tx.put(data, reply=False):
            return cycles, False
        self._tx_seq[_SERIAL] = (fseq + frames) & 0xFF
        tx.counters.frames += frames
        self.mcu.cpu.at_end(tx.kick)
        return cycles + _KICK, True

    def _serial_group(
        self, content: int, fseq: int, pose: tuple[int, int, int, int, int, int]
    ) -> tuple[bytes, int, int]:
        """A pose with its velocity and/or raw frames: (bytes, frames, cycles)."""
        core = self.core
        seq = pose[0]
        parts = []
        cycles = _POSE_FRAME_COST
        if content & _VELOCITY:
            v = core.velocity_raw()
            if (
                v.vx_umps in _I32_LIMITS
                or v.vy_umps in _I32_LIMITS
                or v.omega_uradps in _I32_LIMITS
            ):
                pose = (*pose[:2], pose[2] | _CLAMPED, *pose[3:])
            parts.append(velocity_frame(fseq + 1, seq, v.vx_umps, v.vy_umps, v.omega_uradps))
            cycles += _FRAME_COST[VELOCITY.type_id]
        if content & _RAW:
            r = core.raw_totals()
            ill = self._illegal_counts()
            counters = self.rx.counters
            parts.append(
                raw_frame(
                    fseq + 1 + len(parts),
                    seq,
                    r.count_x,
                    r.count_y,
                    r.gyro_sum_ba32,
                    counters.frames_ok & MASK16,
                    counters.frames_bad & MASK16,
                    (ill[0] + ill[1]) & MASK16,
                )
            )
            cycles += _FRAME_COST[RAW.type_id]
        seq, t32, status, x_um, y_um, heading = pose
        data = pose_frame(fseq, seq, t32, status, x_um, y_um, heading) + b"".join(parts)
        return data, 1 + len(parts), cycles

    def _stream_can(self, pose: tuple[int, int, int, int, int, int]) -> tuple[int, bool]:
        """The group's CAN frames into the transmit queue, the mailboxes loaded at the end of
        the tick: (cycles, whether the group was queued)."""
        seq, t32, status, x_um, y_um, heading = pose
        core = self.core
        content = self._stream_content
        base = self.can_base_id
        rest: list[CanFrame] = []
        if content & _VELOCITY:
            v = core.velocity_raw()
            if _clamped_mm(v.vx_umps) or _clamped_mm(v.vy_umps) or _clamped_mm(v.omega_uradps):
                status |= _CLAMPED
            rest.append(
                CanFrame(
                    base + OFF_VELOCITY, can_velocity(seq, v.vx_umps, v.vy_umps, v.omega_uradps)
                )
            )
        if content & _RAW:
            r = core.raw_totals()
            enc_data, gyro_data = can_raw(seq, r.count_x, r.count_y, r.gyro_sum_ba32)
            rest.append(CanFrame(base + OFF_RAW_ENC, enc_data))
            rest.append(CanFrame(base + OFF_RAW_GYRO, gyro_data))
            ill = self._illegal_counts()
            counts = can_raw_counts(
                seq,
                self.rx.counters.frames_ok & MASK16,
                self.rx.counters.frames_bad & MASK16,
                (ill[0] + ill[1]) & MASK16,
            )
            rest.append(CanFrame(base + OFF_RAW_COUNTS, counts))
        a, b, c = can_pose_frames(seq, t32, status, x_um, y_um, heading)
        pose_frames = [
            CanFrame(base + OFF_POSE_A, a),
            CanFrame(base + OFF_POSE_B, b),
            CanFrame(base + OFF_POSE_C, c),
        ]
        sync = needs_sync(seq, t32, self._last_sync_t)
        if sync:
            pose_frames.insert(0, CanFrame(base + OFF_POSE_SYNC, can_pose_sync(seq, t32)))
        if not self.can_tx.put(pose_frames + rest, reply=False):
            return 0, False
        if sync:
            self._last_sync_t = t32
        self.mcu.cpu.at_end(self.can_tx.kick)
        extra = len(rest) + (1 if sync else 0)
        return int(TICK.can_pose) + extra * int(TICK.can_frame) + int(TX.kick), True

    def _dropped(self) -> int:
        """The group found no room: nothing of it is sent, the next pose says TX_OVERFLOW."""
        self._tx_overflow = True
        self.counters.poses_dropped += 1
        if self.options.link is Link.SERIAL:
            self.serial_tx.counters.groups_dropped += 1
        else:
            self.can_tx.counters.groups_dropped += 1
        return int(TICK.dropped)

    # ---------------------------------------------------------- host requests
    def _take_frames(self, parser: RequestParser, link: Link) -> int:
        if not parser.frames:
            return 0
        for f in parser.frames:
            if len(self._requests) >= REQUEST_QUEUE:
                self.counters.request_overflow += 1
                continue
            self._requests.append((link, f))
        parser.frames.clear()
        self.mcu.nvic.set_pending(Irq.PENDSV)
        return 0

    def _on_host_byte(self) -> int:
        u = self.mcu.usart2
        _ = u.sr
        cycles = int(HOST_RX.usart) + self.serial_parser.feed_byte(u.dr)
        self._take_frames(self.serial_parser, Link.SERIAL)
        return cycles

    def _on_can_rx(self) -> int:
        can = self.mcu.can1
        cycles = 0
        tunnel = self.can_base_id + OFF_TUNNEL_TO_DEVICE
        while can.rf0r & RF0R_FMP0:
            f = can.read_fifo0()
            can.rf0r = RF0R_RFOM0
            cycles += int(HOST_RX.can_frame)
            if f.can_id != tunnel or f.extended or f.rtr:
                self.counters.can_foreign += 1
                continue
            for byte in f.data:
                cycles += self.can_parser.feed_byte(byte)
        self._take_frames(self.can_parser, Link.CAN)
        return max(cycles, 1)

    def _on_pendsv(self) -> int:
        cycles = int(PENDSV.base)
        if self._housekeeping:
            self._housekeeping = False
            self.mcu.iwdg.kr = KR_RELOAD
            cycles += int(PENDSV.housekeeping)
        while self._requests:
            link, f = self._requests.popleft()
            cycles += _commands.handle(self, link, f)
        return cycles

    def reply(self, link: Link, type_id: int, payload: bytes) -> int:
        """Queue a reply frame on ``link`` and start sending it; returns cycles."""
        seq = self._tx_seq[link]
        data = frame(type_id, payload, seq)
        cycles = int(PENDSV.reply) + serial_frame_cycles(len(payload)) + int(TX.kick)
        if link is Link.SERIAL:
            ok = self.serial_tx.put(data, reply=True)
            if ok:
                self.serial_tx.counters.frames += 1
                self.serial_tx.kick()
        else:
            base = self.can_base_id + OFF_TUNNEL_TO_HOST
            frames = [CanFrame(base, data[i : i + 8]) for i in range(0, len(data), 8)]
            ok = self.can_tx.put(frames, reply=True)
            if ok:
                self.can_tx.kick()
            cycles += len(frames) * int(TX.can_move)
        if ok:
            self._tx_seq[link] = (seq + 1) & 0xFF
        else:
            self.counters.replies_dropped += 1
        return cycles
