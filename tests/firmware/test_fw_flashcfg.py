"""The two-slot configuration record: format, choice of slot, and power cuts at every byte."""

from __future__ import annotations

import random
import struct

import crcmod.predefined
import pytest

from firmware_model.firmware import SLOT_SIZE, decode_slot, encode_slot, load, plan_save
from firmware_model.firmware._flashcfg import ERASED, MAGIC, SavePlan, defaults
from protocol.catalogue import PARAMS, PARAMS_BY_NAME

CRCMOD = crcmod.predefined.mkPredefinedCrcFun("crc-32-mpeg")


class FlashModel:
    """Two NOR-flash slots: erase sets 0xFF; programming can only clear bits, in order."""

    def __init__(self) -> None:
        self.slots = [bytearray([ERASED] * SLOT_SIZE) for _ in range(2)]

    def erase(self, slot: int, cut_at: int | None = None) -> None:
        for i in range(SLOT_SIZE if cut_at is None else cut_at):
            self.slots[slot][i] = ERASED

    def program(self, slot: int, offset: int, data: bytes) -> None:
        for i, byte in enumerate(data):
            self.slots[slot][offset + i] &= byte

    def save(self, plan: SavePlan, cut_at: int | None = None, partial: int = 0xFF) -> None:
        """Erase and program; with ``cut_at`` stop after that many programmed bytes, the next
        byte half-programmed (``partial`` selects which of its zero bits made it)."""
        self.erase(plan.slot)
        done = 0
        for offset, data in plan.writes:
            for i, byte in enumerate(data):
                if cut_at is not None and done == cut_at:
                    self.slots[plan.slot][offset + i] &= byte | partial
                    return
                self.program(plan.slot, offset + i, bytes([byte]))
                done += 1

    def view(self) -> list[bytes]:
        return [bytes(s) for s in self.slots]


def _config(seed: int) -> dict[int, int]:
    rng = random.Random(seed)
    values = defaults()
    for p in rng.sample(PARAMS, 8):
        values[p.id] = rng.choice(list(p.choices)) if p.choices else rng.randint(p.lo, p.hi)
    return values


def test_image_layout_and_crc() -> None:
    values = _config(1)
    image = encode_slot(values, 7)
    assert image[:4] == MAGIC
    _, version, count, counter = struct.unpack_from("<4sHHI", image)
    assert (version, count, counter) == (1, len(PARAMS), 7)
    assert struct.unpack_from("<I", image, len(image) - 4)[0] == CRCMOD(image[:-4])
    assert decode_slot(image + b"\xff" * (SLOT_SIZE - len(image))).values == values


def test_refuses_to_encode_bad_values() -> None:
    with pytest.raises(ValueError, match="k_x"):
        encode_slot({PARAMS_BY_NAME["k_x"].id: 0}, 1)
    with pytest.raises(ValueError):
        encode_slot({999: 0}, 1)


def test_defaults_when_both_slots_bad() -> None:
    flash = FlashModel()
    loaded = load(flash.view())
    assert loaded.defaults and loaded.slot is None and loaded.values == defaults()
    flash.slots[0][:] = bytes(random.Random(2).getrandbits(8) for _ in range(SLOT_SIZE))
    assert load(flash.view()).defaults


def test_newest_valid_slot_wins_and_saves_alternate() -> None:
    flash = FlashModel()
    history = []
    for n in range(5):
        values = _config(10 + n)
        plan = plan_save(flash.view(), values)
        assert plan.slot == n % 2 and plan.counter == n + 1
        flash.save(plan)
        history.append(values)
        loaded = load(flash.view())
        assert (loaded.values, loaded.counter, loaded.slot) == (values, n + 1, n % 2)
    # corrupt the newest: the previous one comes back
    flash.slots[0][20] ^= 0x01
    loaded = load(flash.view())
    assert loaded.values == history[-2] and loaded.slot == 1
    # the next save then goes to the corrupt slot, not over the good one
    assert plan_save(flash.view(), _config(99)).slot == 0


def test_unknown_ids_skipped_missing_defaulted_out_of_range_invalid() -> None:
    pid_kx = PARAMS_BY_NAME["k_x"].id
    body = bytearray(struct.pack("<4sHHI", MAGIC, 1, 2, 3))
    body += struct.pack("<Hi", pid_kx, 3 << 29)
    body += struct.pack("<Hi", 999, 5)  # from a newer firmware
    slot = bytes(body) + struct.pack("<I", CRCMOD(bytes(body)))
    loaded = load([slot, b""])
    assert loaded.values[pid_kx] == 3 << 29 and 999 not in loaded.values
    assert len(loaded.missing) == len(PARAMS) - 1 and not loaded.defaults
    bad = bytearray(body)
    struct.pack_into("<Hi", bad, 12, pid_kx, 0)  # out of range, CRC valid
    assert decode_slot(bytes(bad) + struct.pack("<I", CRCMOD(bytes(bad)))) is None


@pytest.mark.parametrize("partial", [0xFF, 0x00, 0x5A])
def test_power_cut_at_every_byte_of_a_save(partial: int) -> None:
    flash = FlashModel()
    flash.save(plan_save(flash.view(), _config(1)))
    flash.save(plan_save(flash.view(), _config(2)))  # both slots hold a config
    before = flash.view()
    old = load(before).values
    new = _config(3)
    plan = plan_save(before, new)
    total = sum(len(d) for _, d in plan.writes)
    outcomes = set()
    for cut in range(total + 1):
        flash.slots = [bytearray(s) for s in before]
        flash.save(plan, cut_at=cut if cut < total else None, partial=partial)
        got = load(flash.view()).values
        assert got in (old, new), f"cut at byte {cut}"
        outcomes.add("new" if got == new else "old")
        if cut < total - 1:
            assert got == old  # the magic is programmed last: incomplete means invalid
    assert outcomes == {"old", "new"}


def test_power_cut_during_the_erase() -> None:
    flash = FlashModel()
    flash.save(plan_save(flash.view(), _config(1)))
    flash.save(plan_save(flash.view(), _config(2)))
    before = flash.view()
    current = load(before).values
    target = plan_save(before, _config(3)).slot
    for cut in range(SLOT_SIZE + 1):
        flash.slots = [bytearray(s) for s in before]
        flash.erase(target, cut_at=cut)
        assert load(flash.view()).values == current
