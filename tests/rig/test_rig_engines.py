"""``opws simulate --engine fast|reference``: the same files, byte for byte, and the same
statistics but for the wall clock and the engine's name, on seeded runs that take the fast
path through its hard cases (dense edges, an overload that loses edges and overruns the gyro
UART, host commands mid-run, the CAN link)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from rig_helpers import PAPER_LINE_15, scenario

from firmware_model.rig import BoardSetup, Rig, RigError, simulate
from firmware_model.rig._board_frame import BoardFrame

#: Wall-clock figures of a summary: the only ones allowed to differ between engines.
WALL_KEYS = ("wall_seconds", "realtime_factor")

#: A start at full acceleration at 2**20 counts/rev: from about 0.06 s the edges come faster
#: than the handlers can take them (edges lost, gyro bytes overrun by 0.08 s).
OVERLOAD = {
    "name": "overload",
    "description": "full acceleration from rest at a very high encoder resolution",
    "settle_s": 0.0,
    "tail_s": 0.0,
    "speed_mps": 1.5,
    "accel_mps2": 3.0,
    "segments": [{"type": "line", "by_m": [0.4, 0.4]}],
}

#: Host requests mid-run: stream changes (rate, content), a pose set, queries.
REQUESTS: list[tuple[float, str, dict[str, int | float]]] = [
    (0.052, "ping", {"token": 7}),
    (0.0605, "set_stream", {"divider": 2, "content": 7}),
    (0.1, "get_info", {}),
    (0.13, "set_pose", {"x_m": 1.0, "y_m": -0.5, "heading_rad": 0.25}),
    (0.2001, "set_stream", {"divider": 1, "content": 1}),
]

CASES: dict[str, dict[str, Any]] = {
    "dense-edges": {
        "scenario": scenario(PAPER_LINE_15, settle_s=0.05, accel_mps2=3.0),
        "profile": "paper",
        "seed": 4,
        "duration_s": 0.35,
        "hardware": {"counts_per_rev_x": 8192, "counts_per_rev_y": 8192},
        "config": {"bias_time_ms": 20},
    },
    "overload": {
        "scenario": scenario(OVERLOAD),
        "profile": "harsh",
        "seed": 3,
        "duration_s": 0.085,
        "hardware": {"counts_per_rev_x": 1 << 20, "counts_per_rev_y": 1 << 20},
        "gyro_input": "rxne",
        "config": {"bias_time_ms": 20},
    },
    "host-commands": {
        "scenario": scenario(PAPER_LINE_15, settle_s=0.05, accel_mps2=3.0),
        "profile": "paper",
        "seed": 9,
        "duration_s": 0.25,
        "config": {"bias_time_ms": 20},
        "requests": REQUESTS,
        "window_s": 0.0037,
    },
    "can-commands": {
        "scenario": scenario(PAPER_LINE_15, settle_s=0.05, accel_mps2=3.0),
        "profile": "harsh",
        "seed": 2,
        "duration_s": 0.25,
        "link": "can",
        "config": {"bias_time_ms": 20},
        "requests": REQUESTS,
    },
}


def _without_wall_clock(doc: dict[str, Any]) -> dict[str, Any]:
    summary = {k: v for k, v in doc["summary"].items() if k not in WALL_KEYS and k != "engine"}
    rest = {k: v for k, v in doc.items() if k not in ("summary", "engine")}
    return {"summary": summary, **rest}


@pytest.mark.parametrize("case", sorted(CASES))
def test_both_engines_write_the_same_files(case: str, tmp_path: Path) -> None:
    kw = dict(CASES[case])
    run = {k: kw.pop(k) for k in ("duration_s", "requests", "window_s") if k in kw}
    setup = BoardSetup(**kw)
    outs = {}
    for engine in ("fast", "reference"):
        out = tmp_path / engine
        # The fast engine with the world in a second process, the reference one in process.
        proc = engine == "fast"
        summary = simulate(setup, **run, out_dir=out, engine=engine, world_process=proc)
        assert summary["engine"] == engine
        outs[engine] = out
    fast, ref = outs["fast"], outs["reference"]
    names = json.loads((fast / "stats.json").read_text())["files"]
    for name in names:
        assert (fast / name).read_bytes() == (ref / name).read_bytes(), name
    doc_f = json.loads((fast / "stats.json").read_text())
    doc_r = json.loads((ref / "stats.json").read_text())
    assert _without_wall_clock(doc_f) == _without_wall_clock(doc_r)
    assert doc_f["engine"]["name"] == "fast" and doc_r["engine"]["name"] == "reference"
    assert doc_r["engine"]["fast_path_edges"] == 0
    summary = doc_f["summary"]
    assert summary["poses_decoded"] > 50
    if case == "overload":  # it did take the hard path: edges lost, gyro bytes overrun
        assert summary["lost_edges"] > 100 and summary["uart_overruns"] > 5
        assert doc_f["engine"]["fast_path_edges"] > 10_000
    elif case == "dense-edges":
        assert summary["lost_edges"] == 0
        assert doc_f["engine"]["fast_path_edges"] > 0.9 * sum(
            doc_f["mcu"]["exti_requests_per_line"]
        )
    else:  # the board answered the host: the stream changed rate and content mid-run
        device = doc_f["firmware"]["device"]
        assert summary["poses_decoded"] < 0.8 * 1000 * run["duration_s"]
        assert device["requests"] == len(REQUESTS) and device["nacks"] == 0, device


def test_the_window_changes_no_file(tmp_path: Path) -> None:
    """``opws simulate``'s long default window against 10 ms windows (and the world in process
    against the world in a second process)."""
    kw = dict(CASES["host-commands"])
    run = {k: kw.pop(k) for k in ("duration_s", "requests", "window_s")}
    run.pop("window_s")
    setup = BoardSetup(**kw)
    simulate(setup, **run, out_dir=tmp_path / "a", window_s=0.01, world_process=False)
    simulate(setup, **run, out_dir=tmp_path / "b")
    for name in ("capture.bin", "truth.tum", "estimate.tum"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name
    docs = [json.loads((tmp_path / d / "stats.json").read_text()) for d in "ab"]
    assert _without_wall_clock(docs[0]) == _without_wall_clock(docs[1])


def test_a_world_in_a_second_process_formats_the_truth_rows() -> None:
    """The truth the rig hands out carries the rows of ``truth.tum`` the world's process
    formatted: the reported point's truth in the board frame, as the rig's process would
    print it, window after window (windows cut across the process's blocks)."""
    rig = Rig("paper-line-1.5", "paper", 1, config={"pose_point": "odometer"}, world_process=True)
    frame = BoardFrame("odometer")
    try:
        for end_s in ("0.0013", "0.07", "0.1", "0.1001", "0.23"):
            truth = rig.advance(rig.cycles(end_s)).truth
            assert truth.tum is not None and len(truth.tum) == len(truth)
            assert truth.tum.data == frame.tum_rows(truth, rig.clock_hz).data, end_s
    finally:
        rig.close()
    assert Rig("idle", window_s=0.001).advance(1000).truth.tum is None  # world in process


def test_a_world_in_a_second_process_cannot_react() -> None:
    rig = Rig("paper-line-1.5", "paper", 1, world_process=True)
    try:
        out = rig.advance(rig.cycles("0.02"))
        assert out.truth.cycle.size == 200 and out.truth.cycle[-1] < out.end_cycle
        for call in (
            lambda: rig.command(0.1, 0, 0),
            rig.release,
            lambda: rig.inject_gyro_fault("crc"),
        ):
            with pytest.raises(RigError, match="second process"):
                call()
    finally:
        rig.close()
    rig.close()  # idempotent


def test_an_unknown_engine_is_refused() -> None:
    with pytest.raises(ValueError, match="engine"):
        simulate(BoardSetup("idle"), duration_s=0.01, engine="turbo")
