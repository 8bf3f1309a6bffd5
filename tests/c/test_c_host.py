"""The C core on the host: warning-free with gcc and clang, every golden vector bit for bit,
and each routine against the Python model on edge cases."""

from __future__ import annotations

import json
import random
import re
import subprocess
from importlib.resources import files
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from c_support import need_compiler

import protocol
from firmware_model.c import SRC_DIR, _build
from firmware_model.c._batch import PARAM_ORDER, HostCore, param_words
from firmware_model.firmware import CORE_PARAMS, OdometryConfig, f32_to_ba64, sin_cos_q62
from firmware_model.firmware._config import derive, wheel_constant
from firmware_model.firmware._crc import crc32_mpeg2
from firmware_model.firmware._encoder import QuadratureDecoder
from firmware_model.firmware._errors import FixedPointOverflowError
from firmware_model.firmware._intmath import mac32x64, mac64, mul32x64, mul64, wrap_i64
from protocol import encode
from protocol.catalogue import PARAMS_BY_NAME

COMPILERS = ("gcc", "clang")
PROTOCOL_VECTORS = json.loads((Path(protocol.__file__).parent / "test_vectors.json").read_text())


@pytest.mark.parametrize("cc", COMPILERS)
def test_vector_checker_reproduces_every_golden_vector(
    cc: str, build_dir: Path, vector_path: Path, vector_doc: dict[str, Any], tmp_path: Path
) -> None:
    need_compiler(cc)
    checker = _build.build_vector_checker(cc, build_dir)  # -std=c99 -Wall -Wextra -Werror -O2
    done = subprocess.run([checker, vector_path], capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "0 mismatched" in done.stdout
    steps = sum(len(c["outputs"]) for c in vector_doc["cases"])
    compared = int(done.stdout.rsplit("check_vectors: ", 1)[1].split()[0])
    assert compared >= steps * 15 + len(vector_doc["units"]["sin_cos_q62"]) * 2
    for case in vector_doc["cases"]:
        assert f"case {case['name']}: bit-exact" in done.stdout
    # ... and it fails on a value changed by one LSB
    tampered = json.loads(json.dumps(vector_doc))
    tampered["cases"][2]["outputs"][777][3] += 1
    valued = next(row for row in tampered["units"]["f32_to_ba64"] if row[1])
    valued[1] = None
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(tampered))
    done = subprocess.run([checker, bad], capture_output=True, text=True, check=False)
    assert done.returncode == 1
    assert "2 mismatched" in done.stdout and "case exact_spins_wrap: MISMATCH" in done.stdout


@pytest.mark.parametrize("cc", COMPILERS)
def test_builds_with_strict_warnings(cc: str, host_cores: dict[str, HostCore]) -> None:
    need_compiler(cc)
    assert cc in host_cores  # built with -Werror; a warning would have failed the fixture


def test_sources_use_stdint_only_no_heap_no_int128() -> None:
    for path in sorted(SRC_DIR.iterdir()):
        if path.suffix not in (".c", ".h"):
            continue
        text = path.read_text()
        includes = {line.split()[1] for line in text.splitlines() if line.startswith("#include")}
        assert includes <= {"<stdint.h>", '"opws_core.h"', '"opws_internal.h"', '"opws_protocol.h"'}
        code = re.sub(r"/\*.*?\*/|//[^\n]*|\"(\\.|[^\"\\])*\"", " ", text, flags=re.S)
        words = set(re.findall(r"[A-Za-z_][A-Za-z_0-9]*", code))
        banned = {"__int128", "malloc", "calloc", "realloc", "free", "float", "double"}
        assert not words & banned, (path.name, words & banned)
        assert not re.search(r"\b\d+\.\d*|\b\d+[eE][+-]?\d", code), path.name  # no FP literal


def _model(fn: Any, *args: int) -> tuple[int, int]:
    try:
        return wrap_i64(fn(*args)), 0
    except FixedPointOverflowError:
        return 0, 1


def _edge_int64(rng: random.Random) -> int:
    r = rng.random()
    if r < 0.25:
        return rng.choice([-(1 << 63), (1 << 63) - 1, 0, 1, -1, 1 << 62, -(1 << 62)])
    if r < 0.5:
        return rng.randint(-(1 << 63), (1 << 63) - 1)
    return rng.choice([1, -1]) * (rng.getrandbits(rng.randint(1, 63)))


def test_products_match_the_model_including_overflow(host: HostCore) -> None:
    rng = random.Random(16)
    n = 4000
    helpers = ((0, mul64, 126), (1, mac64, 126), (2, mul32x64, 94), (3, mac32x64, 94))
    for kind, fn, max_shift in helpers:
        args = []
        for _ in range(n):
            a, b, c, d = (_edge_int64(rng) for _ in range(4))
            if kind >= 2:  # int32 factors
                a = (
                    wrap_i64(a) >> 32
                    if rng.random() < 0.5
                    else rng.randint(-(1 << 31), 1 << 31 - 1)
                )
                c = rng.randint(-(1 << 31), (1 << 31) - 1)
            s = rng.choice([1, 30, 38, 56, 62, 63, 64, 65, 70, 83, rng.randint(1, max_shift)])
            args.append((a, b, c, d, s))
        got = host.products(kind, np.array(args, dtype=np.int64))
        overflows = 0
        for (a, b, c, d, s), (r, ovf) in zip(args, got.tolist(), strict=True):
            want = _model(fn, a, b, s) if kind in (0, 2) else _model(fn, a, b, c, d, s)
            if want[1]:
                overflows += 1
                assert ovf == 1, (kind, a, b, c, d, s)
            else:
                assert (r, ovf) == want, (kind, a, b, c, d, s)
        assert overflows > n // 20  # the overflow check itself was exercised


def test_float_words_and_sin_cos_match(host: HostCore) -> None:
    rng = np.random.default_rng(16)
    words = rng.integers(0, 1 << 32, 20000, dtype=np.uint64).astype(np.uint32)
    small = (rng.integers(90, 127, 20000) << 23) | rng.integers(0, 1 << 23, 20000)
    words = np.concatenate([words, small.astype(np.uint32), np.array([0x3E490FDB, 0xBE490FDB])])
    angles = rng.integers(0, 1 << 63, 20000, dtype=np.uint64) * np.uint64(2)
    angles[:1024] = np.arange(1024, dtype=np.uint64) << np.uint64(54)  # every table point
    ba, valid, sc = host.units(words.astype(np.uint32), angles)
    for w, v, ok in zip(words.tolist(), ba.tolist(), valid.tolist(), strict=True):
        want = f32_to_ba64(w)
        assert (v if ok else None) == want, hex(w)
    for a, (s, c) in zip(angles.tolist(), sc.tolist(), strict=True):
        assert (s, c) == sin_cos_q62(a)


def _random_config(rng: random.Random) -> OdometryConfig:
    values = {}
    for name in CORE_PARAMS:
        p = PARAMS_BY_NAME[name]
        if p.choices:
            values[name] = rng.choice(list(p.choices))
        else:
            values[name] = rng.choice([p.lo, p.hi, rng.randint(p.lo, p.hi)])
    return OdometryConfig.from_raw(values)


def test_derive_matches_the_model_over_the_parameter_ranges(host: HostCore) -> None:
    rng = random.Random(16)
    for _ in range(600):
        cfg = _random_config(rng)
        rc, words = host.derive(param_words(cfg))
        assert rc == 0
        assert words == [int(v) for v in derive(cfg).as_dict().values()], cfg.values
    for d_um, k, cpr in ((5000, 1 << 29, 1 << 20), (200000, 3 << 29, 16), (38000, 1 << 30, 4096)):
        cfg = OdometryConfig.from_raw(
            {"wheel_diameter_x_m": d_um, "k_x": k, "counts_per_rev_x": cpr}
        )
        _, words = host.derive(param_words(cfg))
        assert tuple(words[5:7]) == wheel_constant(d_um, k, cpr)


def test_derive_refuses_a_parameter_out_of_range(host: HostCore) -> None:
    words = param_words(OdometryConfig.from_raw())
    for name, bad in (
        ("step_us", 249),
        ("dir_y", 0),
        ("k_x", (3 << 29) + 1),
        ("gyro_timeout_ms", 1),
    ):
        changed = list(words)
        changed[PARAM_ORDER.index(name)] = bad
        rc, _ = host.derive(changed)
        assert rc == -PARAMS_BY_NAME[name].id, name


def test_quadrature_matches_the_model(host: HostCore) -> None:
    rng = random.Random(16)
    abs_ = [rng.randrange(4) for _ in range(5000)]
    steps, state = host.quad(abs_, 0, (1 << 31) - 3)
    model = QuadratureDecoder(0, (1 << 31) - 3)
    for ab, step in zip(abs_, steps, strict=True):
        before = (model.count, model.illegal)
        model.edge(ab)
        moved = model.count - before[0]
        assert step == (
            2 if model.illegal != before[1] else moved if abs(moved) <= 1 else -moved // abs(moved)
        )
    assert state == [model.count, model.state, model.illegal, model.still]


def test_pose_frame_matches_the_protocol_encoder(host: HostCore) -> None:
    rng = random.Random(16)
    for _ in range(300):
        fields = {
            "pose_seq": rng.getrandbits(32),
            "t_us": rng.getrandbits(32),
            "status": rng.getrandbits(16),
            "x_m": rng.randint(-(1 << 31), (1 << 31) - 1),
            "y_m": rng.randint(-(1 << 31), (1 << 31) - 1),
            "heading_rad": rng.randint(-(1 << 31), (1 << 31) - 1),
        }
        seq = rng.getrandbits(8)
        want = encode("pose", fields, seq=seq, scaled=False)
        assert host.pose_frame(seq, *fields.values()) == want
    vectors = json.loads(
        files("protocol").joinpath("test_vectors.json").read_text(encoding="utf-8")
    )
    for v in vectors:
        if v["name"].split("/")[0] == "pose":
            d = v["decoded"]
            raw = encode("pose", d["fields"], seq=d["seq"])
            assert raw.hex() == v["hex"]
            fields = dict(zip(("x_m", "y_m", "heading_rad"), (0, 0, 0), strict=True))
            del fields
            parsed = [
                int.from_bytes(raw[6 + o : 6 + o + n], "little", signed=sg)
                for o, n, sg in (
                    (0, 4, False),
                    (4, 4, False),
                    (8, 2, False),
                    (10, 4, True),
                    (14, 4, True),
                    (18, 4, True),
                )
            ]
            assert host.pose_frame(d["seq"], *parsed) == raw


def test_crcs_have_their_check_values(host: HostCore) -> None:
    check = b"123456789"
    assert crc32_mpeg2(check) == 0x0376E6E7
    buf = np.frombuffer(check, dtype=np.uint8).copy()
    assert host.lib.opws_crc32_hdlc(buf.ctypes.data, 9, 0xFFFFFFFF) ^ 0xFFFFFFFF == 0xCBF43926
