"""The files derived from the catalogue are current, and outside tools read them as we do."""

from __future__ import annotations

import json
from pathlib import Path

import cantools
import crcmod.predefined
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import protocol
from protocol import CAN_MESSAGES, MESSAGES, crc32, decode, decode_can, encode_can
from tools.commands.protocol_files import expected_files

FOLDER = Path(protocol.__file__).parent
VECTORS = json.loads((FOLDER / "test_vectors.json").read_text())


@pytest.mark.parametrize("path", sorted(expected_files(FOLDER)), ids=lambda p: p.name)
def test_generated_file_is_current(path):
    assert path.read_bytes() == expected_files(FOLDER)[path], (
        f"{path.name} is stale: run 'opws protocol-files'"
    )


def test_crc_is_crc32_iso_hdlc():
    assert crc32(b"123456789") == 0xCBF43926
    reference = crcmod.predefined.mkPredefinedCrcFun("crc-32")
    for frame in (bytes.fromhex(v["hex"]) for v in VECTORS if not v["name"].startswith("can/")):
        assert int.from_bytes(frame[-4:], "little") == reference(frame[:-4])


def test_vectors_cover_every_message_and_can_frame():
    names = {v["name"].split("/")[0] for v in VECTORS}
    assert {m.name for m in MESSAGES} <= names
    can_names = {v["name"].split("/")[1] for v in VECTORS if v["name"].startswith("can/")}
    assert {m.name for m in CAN_MESSAGES} <= can_names
    assert all(set(v) == {"name", "hex", "decoded"} for v in VECTORS)


@pytest.mark.parametrize("vector", VECTORS, ids=lambda v: v["name"])
def test_vector_decodes_to_its_decoded_member(vector):
    data = bytes.fromhex(vector["hex"])
    if vector["name"].startswith("can/"):
        can_id = vector["decoded"]["arbitration_id"]
        got = decode_can(can_id, data)
        assert got is not None
        assert got.to_dict() == vector["decoded"]
    else:
        assert decode(data).to_dict() == vector["decoded"]
        # And the JSON round trip of the decoded member encodes back to the same bytes.
        d = vector["decoded"]
        assert protocol.encode(d["type"], d["fields"], seq=d["seq"]) == data


DB = cantools.database.load_file(str(FOLDER / "opws.dbc"))
STREAM = [m for m in CAN_MESSAGES if m.content != "tunnel"]


def test_dbc_loads_with_the_required_signal_names():
    names = {s.name for m in DB.messages for s in m.signals}
    assert {"x_m", "y_m", "heading_rad", "seq"} <= names
    assert {m.frame_id for m in DB.messages} == {m.can_id() for m in STREAM}


@pytest.mark.parametrize("msg", STREAM, ids=lambda m: m.name)
@settings(max_examples=100, deadline=None)
@given(data=st.data())
def test_cantools_decodes_every_frame_exactly_as_we_do(msg, data):
    raw = data.draw(
        st.fixed_dictionaries({f.name: st.integers(f.raw_min, f.raw_max) for f in msg.fields})
    )
    can_id, payload = encode_can(msg.name, raw, scaled=False)
    ours = decode_can(can_id, payload)
    assert ours is not None
    theirs = DB.decode_message(can_id, payload, decode_choices=False)
    assert theirs == ours.fields
    assert DB.get_message_by_frame_id(can_id).length == len(payload)
