"""The device commands of ``opws``: info, config, record, monitor (in-process and as a process)."""

from __future__ import annotations

import csv
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from host_bench import Bench, start_fake

from protocol import PARAMS_BY_NAME, PROTOCOL_MAJOR, PROTOCOL_MINOR, StreamDecoder
from tools.cli import main


def test_info_json(pty_fake: Bench, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["info", pty_fake.url, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["firmware"] == "0.9.1"
    assert out["protocol"] == f"{PROTOCOL_MAJOR}.{PROTOCOL_MINOR}"
    assert out["device_id"] == "0x0F5E0001" and out["link"] == "serial"
    assert out["rtt_s"] > 0 and out["stream_divider"] >= 1


def test_info_text(pty_fake: Bench, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["info", pty_fake.url]) == 0
    out = capsys.readouterr().out
    version = f"{PROTOCOL_MAJOR}.{PROTOCOL_MINOR}"
    assert "firmware  0.9.1" in out and f"protocol  {version}" in out and "READY" in out


@pytest.mark.parametrize(
    ("argv", "status", "text"),
    [
        (["info", "bogus://x"], 2, "valid forms"),
        (["info", "/dev/opws-none"], 1, "cannot open"),
        (["record", "loop://", "--out", "x.zzz"], 2, "cannot tell the format"),
        (["record", "loop://", "--out", "/no/such/dir/x.csv"], 2, "no such folder"),
        (["monitor", "loop://", "--stream", "pose,colour"], 2, "--stream"),
        (["config", "loop://", "set", "k_x"], 2, "expected NAME=VALUE"),
        (["info", "loop://", "--timeout", "0"], 2, "--timeout"),
    ],
)
def test_bad_input_is_one_line(
    argv: list[str], status: int, text: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(argv) == status
    err = capsys.readouterr().err.strip()
    assert text in err and "\n" not in err and "Traceback" not in err


def test_no_answer_is_a_one_line_timeout(capsys: pytest.CaptureFixture[str]) -> None:
    # loop:// echoes our own requests: no device ever answers.
    assert main(["info", "loop://", "--timeout", "0.05", "--retries", "1"]) == 1
    err = capsys.readouterr().err.strip()
    assert "no reply" in err and "2 attempts" in err and "\n" not in err


def test_config_get_set_save(pty_fake: Bench, capsys: pytest.CaptureFixture[str]) -> None:
    fake = pty_fake.fake
    assert fake is not None
    assert main(["config", pty_fake.url, "get", "wheel_diameter_x_m"]) == 0
    assert capsys.readouterr().out.strip() == "wheel_diameter_x_m = 0.038 m"
    argv = ["config", pty_fake.url, "set", "k_x=1.2", "wheel_diameter_x_m=0.0381m"]
    assert main([*argv, "integration=midpoint"]) == 0
    out = capsys.readouterr().out
    assert "k_x = 1.2" in out and "integration = midpoint" in out
    assert fake.config[PARAMS_BY_NAME["k_x"].id] == round(1.2 * 2**30)
    assert fake.config[PARAMS_BY_NAME["wheel_diameter_x_m"].id] == 38100
    assert fake.config[PARAMS_BY_NAME["integration"].id] == 1
    assert fake.saved != fake.config
    assert main(["config", pty_fake.url, "save"]) == 0
    assert fake.saved == fake.config
    assert main(["config", pty_fake.url, "get"]) == 0
    listing = capsys.readouterr().out
    assert all(name in listing for name in PARAMS_BY_NAME)


def test_config_out_of_range_is_refused_before_sending(
    pty_fake: Bench, capsys: pytest.CaptureFixture[str]
) -> None:
    fake = pty_fake.fake
    assert fake is not None
    assert main(["config", pty_fake.url, "set", "k_x=1.1", "alpha_rad=0.5"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == "opws config: error: alpha_rad: expected -0.1..0.1 rad, got '0.5'"
    assert fake.requests == []  # not even the handshake: nothing was sent


def test_config_device_nack_is_exit_1(pty_fake: Bench, capsys: pytest.CaptureFixture[str]) -> None:
    fake = pty_fake.fake
    assert fake is not None
    fake.faults.nacks["set_config"] = (4, PARAMS_BY_NAME["k_y"].id)
    assert main(["config", pty_fake.url, "set", "k_y=1.1"]) == 1
    err = capsys.readouterr().err.strip()
    assert "OUT_OF_RANGE" in err and "k_y" in err and "\n" not in err


@pytest.mark.parametrize("fmt", ["csv", "tum", "raw"])
def test_record_each_format(pty_fake: Bench, tmp_path: Path, fmt: str) -> None:
    out = tmp_path / f"rec.{fmt}"
    argv = ["record", pty_fake.url, "--out", str(out), "--format", fmt, "--duration", "0.4"]
    assert main(argv) == 0
    # 0.4 s of the fake's stream is some 80 poses; a fake starved by a loaded machine sends
    # fewer, so the count asked is a file with a stream in it, not the machine's speed.
    if fmt == "csv":
        with out.open() as f:
            rows = list(csv.DictReader(f))
        seqs = [int(r["seq"]) for r in rows]
        assert len(rows) > 10 and seqs == sorted(set(seqs))
    elif fmt == "tum":
        data = np.loadtxt(out, comments="#")
        assert data.shape[1] == 8 and data.shape[0] > 10
        assert np.all(np.diff(data[:, 0]) > 0)
    else:
        frames = StreamDecoder().feed(out.read_bytes())
        assert sum(f.type == "pose" for f in frames) > 10


def test_record_can_log(tmp_path: Path) -> None:
    import can

    fake = start_fake("can-virtual")
    out = tmp_path / "bus.blf"
    try:
        assert main(["record", fake.url, "--out", str(out), "--duration", "0.3"]) == 0
    finally:
        fake.stop()
    ids = {m.arbitration_id for m in can.LogReader(str(out))}
    assert {0x100, 0x101, 0x102} <= ids


def test_record_a_replay_stops_at_its_end(
    pty_fake: Bench, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    raw = tmp_path / "c.bin"
    assert main(["record", pty_fake.url, "--out", str(raw), "--duration", "0.3"]) == 0
    out = tmp_path / "c.csv"
    assert main(["record", f"file://{raw}?timing=fast", "--out", str(out)]) == 0
    assert "end of capture" in capsys.readouterr().err
    assert len(out.read_text().splitlines()) > 50


def test_monitor_shows_the_stream(pty_fake: Bench, capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["monitor", pty_fake.url, "--duration", "0.5", "--interval", "0.1"]
    assert main([*argv, "--stream", "pose,velocity"]) == 0
    out = capsys.readouterr().out
    assert "\x1b[" not in out  # not a terminal: plain blocks
    last = out.strip().split("\n\n")[-1]
    assert "state     READY" in last
    assert "body vx +0.500 vy +0.000 m/s" in last  # the fake drives forward at 0.5 m/s
    assert "Hz" in last and "clock" in last
    # No loss but the fake's own (a loaded machine that starves it makes it skip poses).
    lost = re.search(r"lost (\d+)", last)
    assert lost is not None and pty_fake.fake is not None, last
    assert int(lost[1]) <= len(pty_fake.fake.unsent_seqs), last


def _spawn(argv: list[str], tmp_path: Path) -> subprocess.Popen[bytes]:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.Popen(
        [sys.executable, "-m", "tools.cli", *argv],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env=env,
        cwd=tmp_path,
    )


def test_record_stops_cleanly_on_sigint(pty_fake: Bench, tmp_path: Path) -> None:
    out = tmp_path / "rec.csv"
    proc = _spawn(["record", pty_fake.url, "--out", str(out)], tmp_path)
    try:
        # The recording grows under FILE.partial (an output is written whole or not at all).
        partial = out.with_name(out.name + ".partial")
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            if partial.exists() and len(partial.read_bytes().splitlines()) > 20:
                break
            time.sleep(0.05)
        else:
            pytest.fail(f"{partial} never held 20 rows")
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err.decode()
    text = out.read_text()
    assert text.endswith("\n")
    rows = list(csv.reader(text.splitlines()))
    assert len(rows) > 20 and all(len(r) == len(rows[0]) for r in rows)
    assert b"interrupted" in err and b"Traceback" not in err


def test_monitor_redraws_and_exits_on_sigint(pty_fake: Bench, tmp_path: Path) -> None:
    import pty as ptymod

    master, slave = ptymod.openpty()  # a terminal for the monitor's stdout
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        [sys.executable, "-m", "tools.cli", "monitor", pty_fake.url, "--interval", "0.05"],
        stdout=slave,
        stderr=subprocess.PIPE,
        env=env,
        cwd=tmp_path,
    )
    os.close(slave)
    screen = b""
    try:
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and screen.count(b"\x1b[2Kclock") < 3:
            import select

            if select.select([master], [], [], 0.1)[0]:
                screen += os.read(master, 65536)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=10)
        while select.select([master], [], [], 0.1)[0]:
            try:
                chunk = os.read(master, 65536)
            except OSError:
                break
            if not chunk:
                break
            screen += chunk
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
        os.close(master)
    assert proc.returncode == 0, err.decode()
    assert b"\x1b[?25l" in screen and screen.rstrip().endswith(b"\x1b[?25h")  # cursor restored
    assert b"F\x1b[2Kopws monitor" in screen  # moved up and redrew in place
