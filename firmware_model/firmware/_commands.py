"""The command handler (PendSV): every CRC-valid request answered once, in every state.

Rules (PROTOCOL.md section 6, and where it leaves a choice):

- a frame of another major version is counted and dropped, like any receiver does;
- a frame of a device-to-host type (0x00..0x3F: stream and replies) is not a request: it is
  counted and dropped without a reply (a device never answers frames that only it sends);
- any other type the device does not implement: ``nack UNKNOWN_TYPE``;
- a payload shorter than the request's layout: ``nack BAD_LENGTH``; longer: extra bytes
  ignored;
- ``set_config``: unknown id ``UNKNOWN_PARAM``, outside ``lo..hi`` ``OUT_OF_RANGE``, in range
  but not one of an enumeration's values ``BAD_VALUE``; the reply carries the value now stored
  in RAM (boot parameters take effect at the next boot);
- ``set_stream``: a divider above 1000 is ``OUT_OF_RANGE`` for ``stream_divider``, a content
  outside 1..7 ``OUT_OF_RANGE`` for ``stream_content``;
- ``reset``: ``BIAS`` with ``bias_time_ms`` = 0 is ``BAD_STATE`` (parameter ``bias_time_ms``);
  an unknown kind ``BAD_VALUE``;
- while a save runs, every request that would change the configuration (``set_config``,
  ``set_stream``, ``reset DEFAULTS``) and ``save_config`` and ``reset REBOOT`` get ``nack
  BUSY`` (the host retries); ``get_config`` and all the rest are served;
- ``save_config`` is answered when the flash is written and verified (ACK) or failed
  (``nack FLASH_ERROR``), about 250 ms later with the typical erase time.

The handler sees the firmware only through :class:`CommandTarget`, the narrow surface it needs
(the request counters, the configuration store, replies, and one method per effect of a
request); the checks that decide a NACK are pure functions (:func:`check_set_config`,
:func:`check_set_stream`, :func:`check_reset`). Every function returns the cycles it cost
(:data:`firmware_model.firmware._devcosts.PENDSV`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Final, NamedTuple, Protocol

from firmware_model.firmware._board import FW_VERSION, Link
from firmware_model.firmware._devcosts import PENDSV
from firmware_model.firmware._reqparser import RawFrame
from firmware_model.firmware._wire import ACK, CONFIG_VALUE, INFO, NACK, PONG
from protocol.catalogue import (
    BY_TYPE,
    PARAMS_BY_ID,
    PARAMS_BY_NAME,
    PROTOCOL_MAJOR,
    PROTOCOL_MINOR,
    ErrorCode,
    Param,
    ResetKind,
)

_P_BIAS_TIME: Final = PARAMS_BY_NAME["bias_time_ms"].id
_P_DIVIDER: Final = PARAMS_BY_NAME["stream_divider"]
_P_CONTENT: Final = PARAMS_BY_NAME["stream_content"]
_DISPATCH: Final = int(PENDSV.dispatch)
_RESET_KINDS: Final = frozenset(int(k) for k in ResetKind)


class Identity(NamedTuple):
    """What ``info`` reports of the device besides its status and time."""

    device_id: int
    clock_hz: int
    step_us: int


class RequestCounters(Protocol):
    """The counters the handler keeps (fields of the firmware's device counters)."""

    requests: int
    nacks: int
    not_requests: int
    bad_version: int


class ConfigRam(Protocol):
    """The configuration store as the handler uses it."""

    ram: dict[int, int]

    @property
    def busy(self) -> bool:
        """A save is in progress."""
        ...

    def start_save(self, done: Callable[[bool, int], None]) -> bool:
        """Start writing ``ram`` to flash; ``done(ok, counter)`` when it is verified or failed."""
        ...


class CommandTarget(Protocol):
    """What the command handler needs of the firmware, and nothing else."""

    @property
    def counters(self) -> RequestCounters: ...

    @property
    def store(self) -> ConfigRam: ...

    def reply(self, link: Link, type_id: int, payload: bytes) -> int:
        """Queue a reply frame on ``link``; cycles."""
        ...

    def identity(self) -> Identity: ...

    def status_word(self) -> int: ...

    def uptime_us(self) -> int: ...

    def set_pose(self, x_um: int, y_um: int, heading_ba32: int) -> None:
        """Set the reported point's pose from the next step on."""
        ...

    def reset_pose(self) -> None: ...

    def restart_bias(self) -> None: ...

    def config_changed(self, param: Param) -> int:
        """A parameter's RAM value changed: make it effective unless it waits for the boot;
        cycles."""
        ...

    def load_defaults(self) -> int:
        """Put every parameter's default in RAM and make them effective; cycles."""
        ...

    def request_reboot(self, link: Link) -> None:
        """Restart once ``link`` has sent what it holds (the ACK of the request)."""
        ...


#: A NACK a check decides: (error code, param_id of the nack).
Refusal = tuple[ErrorCode, int]


# ---- pure checks: the NACK a request gets, or None ----------------------------------------
def check_set_config(p: Param | None, param_id: int, value: int, busy: bool) -> Refusal | None:
    """``set_config``: unknown id, a save running, out of range, not a choice (in that order)."""
    if p is None:
        return ErrorCode.UNKNOWN_PARAM, param_id
    if busy:
        return ErrorCode.BUSY, p.id
    if not p.lo <= value <= p.hi:
        return ErrorCode.OUT_OF_RANGE, p.id
    if p.choices is not None and value not in p.choices:
        return ErrorCode.BAD_VALUE, p.id
    return None


def check_set_stream(divider: int, content: int, busy: bool) -> Refusal | None:
    """``set_stream``: a save running, then the ranges of stream_divider and stream_content."""
    if busy:
        return ErrorCode.BUSY, 0
    if not _P_DIVIDER.check_raw(divider):
        return ErrorCode.OUT_OF_RANGE, _P_DIVIDER.id
    if not _P_CONTENT.check_raw(content):
        return ErrorCode.OUT_OF_RANGE, _P_CONTENT.id
    return None


def check_reset(kind: int, busy: bool, bias_time_ms: int) -> Refusal | None:
    """``reset``: an unknown kind; BIAS with no estimation configured; DEFAULTS and REBOOT
    while a save runs."""
    if kind not in _RESET_KINDS:
        return ErrorCode.BAD_VALUE, 0
    if kind == ResetKind.BIAS and not bias_time_ms:
        return ErrorCode.BAD_STATE, _P_BIAS_TIME
    if kind in (ResetKind.DEFAULTS, ResetKind.REBOOT) and busy:
        return ErrorCode.BUSY, 0
    return None


# ---- the handler ------------------------------------------------------------------------------
def handle(fw: CommandTarget, link: Link, f: RawFrame) -> int:
    """Carry out one request from ``link`` and queue its reply; returns cycles."""
    counters = fw.counters
    counters.requests += 1
    if f.version != PROTOCOL_MAJOR:
        counters.bad_version += 1
        return _DISPATCH
    msg = BY_TYPE.get(f.type_id)
    if msg is None or msg.direction != "to_device":
        if f.type_id < 0x40:
            counters.not_requests += 1
            return _DISPATCH + int(PENDSV.ignored)
        return _DISPATCH + nack(fw, link, f, ErrorCode.UNKNOWN_TYPE)
    if len(f.payload) < msg.size:
        return _DISPATCH + nack(fw, link, f, ErrorCode.BAD_LENGTH)
    values = msg.struct.unpack_from(f.payload)
    return _DISPATCH + _HANDLERS[msg.name](fw, link, f, values)


def nack(fw: CommandTarget, link: Link, f: RawFrame, code: ErrorCode, param_id: int = 0) -> int:
    """Queue ``nack`` for request ``f``; returns cycles."""
    fw.counters.nacks += 1
    return fw.reply(link, NACK.type_id, NACK.struct.pack(f.type_id, f.seq, code, param_id))


def ack(fw: CommandTarget, link: Link, f: RawFrame) -> int:
    """Queue ``ack`` for request ``f``; returns cycles."""
    return fw.reply(link, ACK.type_id, ACK.struct.pack(f.type_id, f.seq))


def _refused(fw: CommandTarget, link: Link, f: RawFrame, refusal: Refusal) -> int:
    code, param_id = refusal
    busy = int(PENDSV.busy) if code == ErrorCode.BUSY else 0
    return busy + nack(fw, link, f, code, param_id)


def _ping(fw: CommandTarget, link: Link, f: RawFrame, v: tuple[int, ...]) -> int:
    payload = PONG.struct.pack(f.seq, v[0], fw.uptime_us())
    return int(PENDSV.ping) + fw.reply(link, PONG.type_id, payload)


def _get_info(fw: CommandTarget, link: Link, f: RawFrame, v: tuple[int, ...]) -> int:
    ident = fw.identity()
    payload = INFO.struct.pack(
        f.seq,
        PROTOCOL_MAJOR,
        PROTOCOL_MINOR,
        *FW_VERSION,
        ident.device_id,
        ident.clock_hz,
        ident.step_us,
        fw.status_word(),
        fw.uptime_us(),
    )
    return int(PENDSV.get_info) + fw.reply(link, INFO.type_id, payload)


def _set_pose(fw: CommandTarget, link: Link, f: RawFrame, v: tuple[int, ...]) -> int:
    fw.set_pose(v[0], v[1], v[2])
    return int(PENDSV.set_pose) + ack(fw, link, f)


def _reset(fw: CommandTarget, link: Link, f: RawFrame, v: tuple[int, ...]) -> int:
    kind = v[0]
    cost = int(PENDSV.reset)
    refusal = check_reset(kind, fw.store.busy, fw.store.ram[_P_BIAS_TIME])
    if refusal is not None:
        return cost + _refused(fw, link, f, refusal)
    if kind == ResetKind.POSE:
        fw.reset_pose()
    elif kind == ResetKind.BIAS:
        fw.restart_bias()
    elif kind == ResetKind.DEFAULTS:
        cost += fw.load_defaults()
    else:  # REBOOT: the ACK first, then the restart once the link has sent it
        cost += ack(fw, link, f)
        fw.request_reboot(link)
        return cost
    return cost + ack(fw, link, f)


def _config_value(fw: CommandTarget, link: Link, f: RawFrame, pid: int) -> int:
    payload = CONFIG_VALUE.struct.pack(f.seq, pid, fw.store.ram[pid])
    return fw.reply(link, CONFIG_VALUE.type_id, payload)


def _get_config(fw: CommandTarget, link: Link, f: RawFrame, v: tuple[int, ...]) -> int:
    pid = v[0]
    cost = int(PENDSV.get_config)
    if pid not in PARAMS_BY_ID:
        return cost + nack(fw, link, f, ErrorCode.UNKNOWN_PARAM, pid)
    return cost + _config_value(fw, link, f, pid)


def _set_config(fw: CommandTarget, link: Link, f: RawFrame, v: tuple[int, ...]) -> int:
    pid, value = v
    cost = int(PENDSV.set_config)
    p = PARAMS_BY_ID.get(pid)
    refusal = check_set_config(p, pid, value, fw.store.busy)
    if refusal is not None:
        return cost + _refused(fw, link, f, refusal)
    assert p is not None
    ram = fw.store.ram
    if ram[pid] != value:
        ram[pid] = value
        cost += fw.config_changed(p)
    return cost + _config_value(fw, link, f, pid)


def _save_config(fw: CommandTarget, link: Link, f: RawFrame, v: tuple[int, ...]) -> int:
    if fw.store.busy:
        return _refused(fw, link, f, (ErrorCode.BUSY, 0))

    def done(ok: bool, _counter: int) -> None:
        if ok:
            ack(fw, link, f)
        else:
            nack(fw, link, f, ErrorCode.FLASH_ERROR)

    fw.store.start_save(done)
    return int(PENDSV.save_start)


def _set_stream(fw: CommandTarget, link: Link, f: RawFrame, v: tuple[int, ...]) -> int:
    divider, content = v
    cost = int(PENDSV.set_stream)
    refusal = check_set_stream(divider, content, fw.store.busy)
    if refusal is not None:
        return cost + _refused(fw, link, f, refusal)
    ram = fw.store.ram
    changed = ram[_P_DIVIDER.id] != divider or ram[_P_CONTENT.id] != content
    ram[_P_DIVIDER.id] = divider
    ram[_P_CONTENT.id] = content
    if changed:
        cost += fw.config_changed(_P_DIVIDER)
    return cost + ack(fw, link, f)


_HANDLERS: Final[dict[str, Callable[[CommandTarget, Link, RawFrame, tuple[int, ...]], int]]] = {
    "ping": _ping,
    "get_info": _get_info,
    "set_pose": _set_pose,
    "reset": _reset,
    "get_config": _get_config,
    "set_config": _set_config,
    "save_config": _save_config,
    "set_stream": _set_stream,
}
