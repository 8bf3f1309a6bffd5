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

Every function returns the cycles it cost (:data:`firmware_model.firmware._devcosts.PENDSV`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from firmware_model.firmware._board import FW_VERSION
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
    ResetKind,
)

if TYPE_CHECKING:
    from firmware_model.firmware._device import Firmware

_P_BIAS_TIME = PARAMS_BY_NAME["bias_time_ms"].id
_P_DIVIDER = PARAMS_BY_NAME["stream_divider"]
_P_CONTENT = PARAMS_BY_NAME["stream_content"]
_DISPATCH = int(PENDSV.dispatch)


def handle(fw: Firmware, link: str, f: RawFrame) -> int:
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


def nack(fw: Firmware, link: str, f: RawFrame, code: ErrorCode, param_id: int = 0) -> int:
    """Queue ``nack`` for request ``f``; returns cycles."""
    fw.counters.nacks += 1
    return fw.reply(link, NACK.type_id, NACK.struct.pack(f.type_id, f.seq, code, param_id))


def ack(fw: Firmware, link: str, f: RawFrame) -> int:
    """Queue ``ack`` for request ``f``; returns cycles."""
    return fw.reply(link, ACK.type_id, ACK.struct.pack(f.type_id, f.seq))


def _ping(fw: Firmware, link: str, f: RawFrame, v: tuple[int, ...]) -> int:
    payload = PONG.struct.pack(f.seq, v[0], fw.uptime_us())
    return int(PENDSV.ping) + fw.reply(link, PONG.type_id, payload)


def _get_info(fw: Firmware, link: str, f: RawFrame, v: tuple[int, ...]) -> int:
    payload = INFO.struct.pack(
        f.seq,
        PROTOCOL_MAJOR,
        PROTOCOL_MINOR,
        *FW_VERSION,
        fw.options.device_id,
        fw.mcu.clock.hclk_hz,
        fw.step_us,
        fw.status_word(),
        fw.uptime_us(),
    )
    return int(PENDSV.get_info) + fw.reply(link, INFO.type_id, payload)


def _set_pose(fw: Firmware, link: str, f: RawFrame, v: tuple[int, ...]) -> int:
    fw.core.set_pose(v[0], v[1], v[2])
    return int(PENDSV.set_pose) + ack(fw, link, f)


def _reset(fw: Firmware, link: str, f: RawFrame, v: tuple[int, ...]) -> int:
    kind = v[0]
    cost = int(PENDSV.reset)
    if kind == ResetKind.POSE:
        fw.core.reset_pose()
    elif kind == ResetKind.BIAS:
        if not fw.store.ram[_P_BIAS_TIME]:
            return cost + nack(fw, link, f, ErrorCode.BAD_STATE, _P_BIAS_TIME)
        fw.restart_bias()
    elif kind == ResetKind.DEFAULTS:
        if fw.store.busy:
            return cost + int(PENDSV.busy) + nack(fw, link, f, ErrorCode.BUSY)
        fw.store.ram = {p.id: p.default for p in PARAMS_BY_ID.values()}
        cost += fw.apply_config(core=True)
    elif kind == ResetKind.REBOOT:
        if fw.store.busy:
            return cost + int(PENDSV.busy) + nack(fw, link, f, ErrorCode.BUSY)
        cost += ack(fw, link, f)
        fw.request_reboot(link)
        return cost
    else:
        return cost + nack(fw, link, f, ErrorCode.BAD_VALUE)
    return cost + ack(fw, link, f)


def _config_value(fw: Firmware, link: str, f: RawFrame, pid: int) -> int:
    payload = CONFIG_VALUE.struct.pack(f.seq, pid, fw.store.ram[pid])
    return fw.reply(link, CONFIG_VALUE.type_id, payload)


def _get_config(fw: Firmware, link: str, f: RawFrame, v: tuple[int, ...]) -> int:
    pid = v[0]
    cost = int(PENDSV.get_config)
    if pid not in PARAMS_BY_ID:
        return cost + nack(fw, link, f, ErrorCode.UNKNOWN_PARAM, pid)
    return cost + _config_value(fw, link, f, pid)


def _set_config(fw: Firmware, link: str, f: RawFrame, v: tuple[int, ...]) -> int:
    pid, value = v
    cost = int(PENDSV.set_config)
    p = PARAMS_BY_ID.get(pid)
    if p is None:
        return cost + nack(fw, link, f, ErrorCode.UNKNOWN_PARAM, pid)
    if fw.store.busy:
        return cost + int(PENDSV.busy) + nack(fw, link, f, ErrorCode.BUSY, pid)
    if not p.lo <= value <= p.hi:
        return cost + nack(fw, link, f, ErrorCode.OUT_OF_RANGE, pid)
    if p.choices is not None and value not in p.choices:
        return cost + nack(fw, link, f, ErrorCode.BAD_VALUE, pid)
    changed = fw.store.ram[pid] != value
    fw.store.ram[pid] = value
    if changed and not p.at_boot:
        cost += fw.apply_config(core=fw.uses_core(p.name))
    return cost + _config_value(fw, link, f, pid)


def _save_config(fw: Firmware, link: str, f: RawFrame, v: tuple[int, ...]) -> int:
    if fw.store.busy:
        return int(PENDSV.busy) + nack(fw, link, f, ErrorCode.BUSY)

    def done(ok: bool, _counter: int) -> None:
        if ok:
            ack(fw, link, f)
        else:
            nack(fw, link, f, ErrorCode.FLASH_ERROR)

    fw.store.start_save(done)
    return int(PENDSV.save_start)


def _set_stream(fw: Firmware, link: str, f: RawFrame, v: tuple[int, ...]) -> int:
    divider, content = v
    cost = int(PENDSV.set_stream)
    if fw.store.busy:
        return cost + int(PENDSV.busy) + nack(fw, link, f, ErrorCode.BUSY)
    if not _P_DIVIDER.check_raw(divider):
        return cost + nack(fw, link, f, ErrorCode.OUT_OF_RANGE, _P_DIVIDER.id)
    if not _P_CONTENT.check_raw(content):
        return cost + nack(fw, link, f, ErrorCode.OUT_OF_RANGE, _P_CONTENT.id)
    fw.store.ram[_P_DIVIDER.id] = divider
    fw.store.ram[_P_CONTENT.id] = content
    cost += fw.apply_config(core=False)
    return cost + ack(fw, link, f)


_HANDLERS = {
    "ping": _ping,
    "get_info": _get_info,
    "set_pose": _set_pose,
    "reset": _reset,
    "get_config": _get_config,
    "set_config": _set_config,
    "save_config": _save_config,
    "set_stream": _set_stream,
}
