"""The configuration store on flash: save, BUSY, verification, power cuts at every stage."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from firmware_model.firmware import SLOT_SIZE, decode_slot, encode_slot, load
from firmware_model.mcu import FlashLayout, Irq, handler_spans
from protocol import PARAMS, PARAMS_BY_NAME, ErrorCode, ResetKind, StatusFlag

sys.path.insert(0, str(Path(__file__).parent))
from test_fw_device_bench import MS, Board

KX = PARAMS_BY_NAME["k_x"]
SMALL = FlashLayout(page_bytes=1024)  # erase 15.6 ms instead of 250 ms: the same state machine


def _image(slots: list[tuple[int, int] | None], layout: FlashLayout = SMALL) -> bytes:
    """Flash pages holding, per slot, (k_x raw, counter) or nothing."""
    pages = []
    for spec in slots:
        page = bytearray(b"\xff" * layout.page_bytes)
        if spec is not None:
            raw = {p.id: p.default for p in PARAMS}
            raw[KX.id] = spec[0]
            rec = encode_slot(raw, counter=spec[1])
            page[: len(rec)] = rec
        pages.append(bytes(page))
    return b"".join(pages)


def _boot_kx(image: bytes, layout: FlashLayout = SMALL) -> tuple[int, bool]:
    """k_x the firmware boots with from ``image`` and whether it runs on defaults."""
    board = Board(image=image, gyro=False, layout=layout)
    return board.fw.store.ram[KX.id], board.fw.store.defaults


def _save(board: Board, kx: int, seq: int = 1) -> None:
    board.request("set_config", {"param_id": KX.id, "value": kx}, seq, scaled=False)
    board.request("save_config", {}, seq + 1)


def test_save_is_acknowledged_after_verification_and_loads_at_the_next_boot() -> None:
    layout = FlashLayout()  # the real 16-Kbyte sectors: erase 250 ms (DS8626 typical)
    board = Board({"bias_time_ms": 0}, layout=layout, precise=True)
    board.run_ms(3)
    _save(board, KX.default + 12345)
    board.run_ms(320)
    assert board.reply_to(1).fields["value"] == KX.default + 12345
    ack = board.reply_to(2)
    assert ack.type == "ack"
    t_ack = next(t for t, f in board.frames if f is ack)
    erase = board.mcu.flash.erase_cycles
    assert erase == 42_000_000 and t_ack - 3 * MS > erase  # not before the sector is erased
    assert t_ack - 3 * MS < 168_000_000  # within 1 s (PROTOCOL.md section 6)
    statuses = [p.fields["status"] for t, p in board.frames if p.type == "pose"]
    unsaved = [bool(s & StatusFlag.CONFIG_UNSAVED) for s in statuses]
    assert unsaved[4] and not unsaved[-1]  # flagged while unsaved, cleared by the save
    image = board.mcu.flash.image()
    assert _boot_kx(image, layout) == (KX.default + 12345, False)
    records = [decode_slot(image[i * layout.page_bytes :][:SLOT_SIZE]) for i in (0, 1)]
    assert records[0] is not None and records[1] is not None
    assert (records[0].counter, records[1].counter) == (1, 2)  # the other slot, counter + 1


def test_requests_during_a_save_get_busy_or_are_served() -> None:
    board = Board({"bias_time_ms": 0}, layout=SMALL)
    board.run_ms(3)
    _save(board, KX.default + 1)
    board.run_ms(2)
    assert board.fw.store.busy
    board.request("set_config", {"param_id": KX.id, "value": KX.default + 2}, 10, scaled=False)
    board.request("save_config", {}, 11)
    board.request("set_stream", {"divider": 2, "content": 1}, 12)
    board.request("reset", {"kind": int(ResetKind.DEFAULTS)}, 13)
    board.request("reset", {"kind": int(ResetKind.REBOOT)}, 14)
    board.request("get_config", {"param_id": KX.id}, 15)
    board.request("ping", {"token": 9}, 16)
    board.run_ms(30)
    for seq in (10, 11, 12, 13, 14):
        r = board.reply_to(seq)
        assert (r.type, r.fields["error"]) == ("nack", ErrorCode.BUSY)
    assert board.reply_to(15).fields["value"] == KX.default + 1
    assert board.reply_to(16).type == "pong"
    assert board.reply_to(2).type == "ack" and not board.fw.store.busy
    assert board.fw.reboots == 0


@pytest.mark.pure_python  # (patches a method of the flash model)
def test_a_refused_flash_write_is_a_flash_error_and_the_old_config_survives() -> None:
    board = Board(image=_image([(KX.default + 5, 1), None]), layout=SMALL, gyro=False)
    board.run_ms(2)
    board.mcu.flash.program_word = lambda address, value: False  # type: ignore[method-assign]
    _save(board, KX.default + 6)
    board.run_ms(30)
    r = board.reply_to(2)
    assert (r.type, r.fields["error"]) == ("nack", ErrorCode.FLASH_ERROR)
    assert board.fw.store.counters.saves_failed == 1 and board.fw.store.unsaved
    assert _boot_kx(board.mcu.flash.image()) == (KX.default + 5, False)


def test_both_slots_invalid_boots_on_defaults_and_says_so() -> None:
    image = bytearray(_image([(KX.default + 5, 1), (KX.default + 6, 2)]))
    image[40] ^= 0x10  # a flipped bit in each record: CRC mismatch
    image[SMALL.page_bytes + 40] ^= 0x01
    board = Board(image=bytes(image), layout=SMALL)
    board.run_ms(5)
    assert board.fw.store.defaults and board.fw.store.ram[KX.id] == KX.default
    assert all(p.fields["status"] & StatusFlag.CONFIG_DEFAULTS for p in board.poses())


def _timeline(image: bytes) -> tuple[int, int, list[int], int]:
    """A save without a cut: erase start and length, each FLASH handler start, word time."""
    board = Board(image=image, layout=SMALL, gyro=False, trace=True)
    board.run_ms(2)
    _save(board, KX.default + 777)
    board.run_ms(30)
    assert board.reply_to(2).type == "ack"
    saves = [s for s, _e in handler_spans(board.mcu.trace, Irq.PENDSV)]
    erase_start = saves[-1]  # the PendSV run that handled save_config started the erase
    flash = [s for s, _e in handler_spans(board.mcu.trace, Irq.FLASH)]
    return erase_start, board.mcu.flash.erase_cycles, flash, board.mcu.flash.program_cycles


@pytest.mark.parametrize(
    "slots",
    [[(KX.default + 100, 1), None], [(KX.default + 100, 1), (KX.default + 200, 2)]],
    ids=["first-save-into-the-empty-slot", "second-save-over-the-older-slot"],
)
def test_a_power_cut_at_any_stage_of_a_save_leaves_the_old_or_the_new_config(
    slots: list[tuple[int, int] | None],
) -> None:
    image = _image(slots)
    old = max((s for s in slots if s is not None), key=lambda s: s[1])[0]
    new = KX.default + 777
    e0, erase, flash_starts, program = _timeline(image)
    # 1 erase + the words of the record after the magic (head 12 + 6 per parameter + CRC 4,
    # less the 4 magic bytes) + the magic word, each ending in a FLASH handler: the handler
    # after the last word verifies and acknowledges.
    words = -(-(12 + 6 * len(PARAMS)) // 4) + 1
    assert len(flash_starts) == words + 1
    cuts = [e0 + 1, e0 + erase // 3, e0 + erase - 1, e0 + erase + 3]
    for s in flash_starts[:-1]:
        cuts += [s + program // 2, s + program - 1, s + program + 3]
    cuts.append(flash_starts[-1] + 100)  # during the verification
    outcomes = []
    for cut in cuts:
        board = Board(image=image, layout=SMALL, gyro=False)
        board.run_ms(2)
        _save(board, new)
        board.mcu.power_cut(cut)
        board.run_until(cut + 1)
        assert board.mcu.halted == "power cut"
        kx, defaults = _boot_kx(board.mcu.flash.image())
        assert not defaults and kx in (old, new), (cut, kx)
        outcomes.append(kx)
    # old until the magic word is fully programmed, new from then on, never back
    switch = outcomes.index(new)
    assert all(k == old for k in outcomes[:switch]) and all(k == new for k in outcomes[switch:])
    assert cuts[switch] > flash_starts[-2]  # only after the last (magic) word was started


def test_load_prefers_the_higher_counter_and_skips_a_half_written_slot() -> None:
    """The slot logic the store relies on, checked on images the store itself wrote."""
    image = _image([(KX.default + 1, 7), (KX.default + 2, 8)])
    pages = [image[: SMALL.page_bytes][:SLOT_SIZE], image[SMALL.page_bytes :][:SLOT_SIZE]]
    assert load(pages).values[KX.id] == KX.default + 2
    half = bytearray(pages[1])
    half[0:4] = b"\xff\xff\xff\xff"  # magic not yet programmed
    assert load([pages[0], bytes(half)]).values[KX.id] == KX.default + 1
