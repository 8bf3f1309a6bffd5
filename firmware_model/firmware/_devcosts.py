"""Cycle costs of the device handlers beyond the core routines' own (:mod:`._costs`).

Each handler returns the sum of the device-level path costs below and the costs the core
routines return for their own paths. What the C core contains is measured (``_costs``, and here
the frame builder: :func:`frame_build_cycles`, the opws_frame_encode/opws_pose_frame of
``firmware_model/c`` measured on the Cortex-M4 build, ``cycles_m4.json``). The rest -- register
accesses of the peripherals, ring buffers, the command handlers, flash and CAN bookkeeping --
has no C counterpart yet: those figures are DECLARED, operation counts priced with the Arm
Cortex-M4 TRM timings (ALU/MUL 1, LDR/STR 2 (1 pipelined), LDRD/STRD 3, taken branch 3;
peripheral registers on the APB bus priced as 2-cycle loads/stores, RM0090 "bus
architecture"), estimates to +-30 %, and every one says so in its reason ("declared").
"""

from __future__ import annotations

from typing import Final

from firmware_model.firmware import _costs, _flashcfg
from firmware_model.mcu import CostTable
from protocol.catalogue import PARAMS


def _table(name: str, **paths: tuple[int, str]) -> CostTable:
    """A CostTable whose reasons say where each figure comes from: ``measured`` (the C core
    on the Cortex-M4 build) or ``declared`` (an operation count; everything not yet in C)."""
    marked = {
        path: (cycles, why if why.startswith(("declared", "measured")) else f"declared: {why}")
        for path, (cycles, why) in paths.items()
    }
    return CostTable(name, **marked)


#: The flash record the save, verify and restart paths decode: one entry per parameter.
FLASH_ENTRIES: Final = len(PARAMS)
#: Bytes under a slot's CRC-32: the header and the entries (12 + 6 per entry).
FLASH_CRC_BYTES: Final = _flashcfg._HEAD.size + FLASH_ENTRIES * _flashcfg._ENTRY.size
_VERIFY: Final = 9 * FLASH_CRC_BYTES + 6 * FLASH_ENTRIES + 52
_REBOOT_SLOTS: Final = 2 * (9 * FLASH_CRC_BYTES + 10 * FLASH_ENTRIES)

_FRAME: Final = _costs.TABLE["fits"]["frame"]
#: Measured: opws_frame_encode's cost without payload, and per payload byte (copy and CRC).
FRAME_BASE: Final = round(_FRAME["base"])
FRAME_PER_BYTE: Final = round(_FRAME["per_payload_byte"])


def frame_build_cycles(payload_bytes: int) -> int:
    """Measured: build one serial frame (header, payload, CRC-32/ISO-HDLC, 10 + n bytes), the
    C core's opws_frame_encode (a fit over 0-, 16- and 64-byte payloads; the pose frame's own
    packer, opws_pose_frame, is within 10 % of it, a test checks)."""
    return FRAME_BASE + FRAME_PER_BYTE * payload_bytes


#: Measured: the stream frames built by their own packers (opws_pose_frame, ...velocity..., raw).
STREAM_FRAME: Final = {
    name: int(_costs.TABLE["handlers"][f"{name}_frame"]["cycles"])
    for name in ("pose", "velocity", "raw")
}


#: Declared: copying a built frame into the TX ring (1 per 2 bytes, word stores) and the index.
def ring_copy_cycles(frame_bytes: int) -> int:
    return (frame_bytes + 1) // 2 + 4


def serial_frame_cycles(payload_bytes: int) -> int:
    """Build one serial frame into the TX ring: :func:`frame_build_cycles` (measured) plus the
    ring copy (1 per 2 bytes, word stores) and index update (4), declared."""
    return frame_build_cycles(payload_bytes) + ring_copy_cycles(10 + payload_bytes)


EDGE: Final = _table(
    "EXTI encoder edge (EXTI0..3)",
    legal=(
        6 + _costs.QUAD_EDGE.cycles,
        "declared: EXTI_PR write (2), GPIOA_IDR read (2), UBFX and BFI to the AB state (2); "
        f"then measured: QUAD_EDGE ({_costs.QUAD_EDGE.cycles}, opws_quad_edge)",
    ),
    illegal=(
        6 + _costs.QUAD_EDGE_ILLEGAL.cycles,
        "declared: as legal (6); then measured: QUAD_EDGE_ILLEGAL "
        f"({_costs.QUAD_EDGE_ILLEGAL.cycles}): the illegal counter instead of the count",
    ),
)

GYRO: Final = _table(
    "gyro input (USART1, DMA2_Stream2)",
    rxne=(4, "USART1_SR then USART1_DR read (2 + 2), ahead of the parser's byte path"),
    idle=(
        6,
        "SR then DR read to clear IDLE (4), call of the ring drain (2); CHUNK_BASE of the "
        "parser covers the NDTR read and the ring wrap",
    ),
    dma=(5, "DMA2 LISR read and LIFCR write to clear HTIF/TCIF (3), call of the ring drain (2)"),
)

TICK: Final = _table(
    "TIM6 tick: latch, step, stream",
    entry=(
        26,
        "TIM6_SR.UIF clear (2), DWT_CYCCNT read and 64-bit extension (6), tick and step "
        "counters (4), previous latch load (LDRD x2, 6), state machine update (8)",
    ),
    latch_exti=(8, "CPSID, LDR of both software counters, CPSIE, STRD of the latch (8)"),
    latch_timer=(
        6,
        "LDR TIM2_CNT and LDR TIM3_CNT back to back (2 + 2; 2 cycles of skew), STRD (2); plus "
        f"TIMER_READ ({_costs.TIMER_READ.cycles}, measured) per axis",
    ),
    status=(18, "status word: OR of state, core, receiver, encoder and config flags (18)"),
    enc_faults=(10, "illegal counters against the last queued pose, per axis (2 x 5)"),
    clear_latched=(8, "clear the latched flags of core, receiver and device (4 stores, 8)"),
    pose_frame=(
        STREAM_FRAME["pose"] + ring_copy_cycles(32),
        f"measured: opws_pose_frame ({STREAM_FRAME['pose']}); then declared: ring copy (20)",
    ),
    velocity_frame=(
        STREAM_FRAME["velocity"] + ring_copy_cycles(26),
        f"measured: opws_velocity_frame ({STREAM_FRAME['velocity']}); then declared: ring copy "
        "(17)",
    ),
    raw_frame=(
        STREAM_FRAME["raw"] + ring_copy_cycles(32),
        f"measured: opws_raw_frame ({STREAM_FRAME['raw']}); then declared: ring copy (20)",
    ),
    room_check=(8, "free bytes of the TX ring against the group size (8)"),
    dropped=(8, "group refused: TX_OVERFLOW latched, dropped counter (8)"),
    can_pose=(
        48,
        "TSR read (2), three mailboxes: TIxR, TDTxR, TDLxR, TDHxR stores and data packing "
        "(3 x 14 = 42), TXRQ bits (4)",
    ),
    can_frame=(
        14,
        "a velocity or raw frame packed into the CAN software queue (10) + index (4)",
    ),
    housekeeping=(4, "every 50 ticks: SCB_ICSR.PENDSVSET for the watchdog reload (4)"),
    boot_leave=(12, "first gyro frame after boot: start the bias estimation (12)"),
    reboot=(
        _REBOOT_SLOTS + _costs.DERIVE.cycles + 600,
        f"in-place restart: both flash slots decoded (2 x ({FLASH_CRC_BYTES} CRC bytes x 9 + "
        f"{FLASH_ENTRIES} entries x 10) = {_REBOOT_SLOTS}), derive() ({_costs.DERIVE.cycles}, "
        "measured), peripheral re-initialisation (~300 register writes, 600)",
    ),
)

TX: Final = _table(
    "transmit (DMA1_Stream6 TC, CAN1_TX, and the kick from other handlers)",
    kick=(
        16,
        "SxCR.EN read (2), ring tail advance (4), LIFCR clear (2), M0AR/NDTR writes and EN "
        "set (6) or TCIE set (2)",
    ),
    dma_irq=(6, "DMA1 HISR read and HIFCR write (3), call of the kick (3)"),
    can_irq=(8, "CAN_TSR read and RQCPx clear (4), TMEIE update (4)"),
    can_move=(16, "one queued frame into a free mailbox: 4 register stores, TXRQ, index (16)"),
)

HOST_RX: Final = _table(
    "host request bytes (USART2 RXNE, CAN1_RX0)",
    usart=(4, "USART2_SR then USART2_DR read (2 + 2), ahead of the parser"),
    can_frame=(
        18,
        "CAN_RI0R, RDT0R, RDL0R, RDH0R reads (8), RF0R.RFOM0 release (2), identifier check "
        "(4), DLC and byte loop set-up (4); plus the parser per data byte",
    ),
    hunt=(8, "parser, hunting the sync: LDR state, CMP, branch, STRB, STR (8)"),
    collect=(
        18,
        "parser, header or payload byte: STRB into the frame buffer (2), CRC step (9), "
        "index and length compare (7)",
    ),
    crc_byte=(9, "parser, one of the 4 CRC bytes: STRB (2), index and compare (7)"),
    complete=(
        40,
        "frame complete: load and compare the CRC (6), queue slot copy by words (24), "
        "SCB_ICSR.PENDSVSET (4), reset (6)",
    ),
    refused=(
        20,
        "false start (oversize length or CRC): counter (5), set-up of the re-scan of the held "
        "bytes (15); each re-scanned byte then takes its own path",
    ),
    queue_full=(10, "request queue full: frame counted and dropped (10)"),
)

FLASH: Final = _table(
    "flash save state machine (FLASH EOP)",
    step=(
        18,
        "FLASH_SR read and EOP clear (4), next word: load from the image (3), address (2), "
        "FLASH_CR.PG and the word store (6), index (3)",
    ),
    verify=(
        _VERIFY,
        f"after the magic word: read back and decode the slot (CRC over {FLASH_CRC_BYTES} "
        f"bytes x 9 = {9 * FLASH_CRC_BYTES}, {FLASH_ENTRIES} entry compares x 6 = "
        f"{6 * FLASH_ENTRIES}, 52 of set-up), lock the flash, queue the reply",
    ),
    error=(20, "WRPERR/PGAERR/PGSERR seen: lock the flash, queue a FLASH_ERROR nack (20)"),
)

PENDSV: Final = _table(
    "PendSV: requests and housekeeping",
    base=(20, "entry bookkeeping: read and clear the work flags (12), loop over the queue (8)"),
    housekeeping=(8, "IWDG_KR = 0xAAAA (2), CONFIG_UNSAVED refresh flag (6)"),
    dispatch=(
        30,
        "one request: version and type checks (8), length check (6), table dispatch (6), "
        "queue slot release (10)",
    ),
    ignored=(12, "a frame of a device-to-host type: counted and dropped (12)"),
    ping=(8, "token load (3), uptime: DWT_CYCCNT 64-bit read and division by cycles/us (5)"),
    get_info=(40, "20 field stores of the info payload (40)"),
    set_pose=(30, "three int32 loads and range-free stores into the pending set_pose (30)"),
    reset=(20, "kind dispatch and the reset's own bookkeeping (20)"),
    get_config=(
        24,
        f"id lookup in the parameter table (binary search over {FLASH_ENTRIES}, 16) + load (8)",
    ),
    set_config=(
        60,
        "id lookup (16), range and enumeration checks (20), store and CONFIG_UNSAVED (24)",
    ),
    derive=(
        _costs.DERIVE.cycles,
        "measured: the configuration re-derived, " + _costs.DERIVE.reason,
    ),
    save_start=(
        4400,
        "plan_save(): decode both slots (2 x 1450), encode the image with its CRC (1450), "
        "FLASH_KEYR unlock, EOPIE and the sector erase start (50)",
    ),
    set_stream=(40, "two range checks and stores (40)"),
    reply=(
        20,
        "reply header and queue bookkeeping (20); plus the frame build of "
        "serial_frame_cycles(L) or the CAN tunnel frames",
    ),
    busy=(10, "a save is running: BUSY nack prepared (10)"),
)


def describe() -> str:
    """Every device cost table as markdown (docs/firmware.md embeds it; a test compares)."""
    tables = (EDGE, GYRO, TICK, HOST_RX, TX, FLASH, PENDSV)
    return "\n\n".join(t.describe() for t in tables)
