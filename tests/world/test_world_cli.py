"""``opws world`` and ``opws scenarios``: files, formats, determinism, refusals."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

from firmware_model.world import World
from tools.cli import main

ARGS = ["--scenario", "paper-line-1.5", "--profile", "harsh", "--seed", "4", "--duration", "9"]
FILES = ("truth.tum", "truth_odometer.tum", "gyro.bin", "gyro_bytes.csv", "encoders.csv",
         "world.json")  # fmt: skip


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("w") / "run"
    assert main(["world", *ARGS, "--out", str(out)]) == 0
    return out


def test_files_match_the_world_run(run_dir: Path):
    c = World("paper-line-1.5", "harsh", seed=4).run(duration_s=9.0)
    lines = (run_dir / "encoders.csv").read_text().splitlines()
    assert lines[0] == "# clock_hz=168000000"
    assert lines[1] == "cycle,wheel,channel,level"
    rows = [r.split(",") for r in lines[2:]]
    assert len(rows) == c.edge_cycle.size
    cyc = np.array([int(r[0]) for r in rows])
    line = np.array([(r[1] == "y") * 2 + (r[2] == "B") for r in rows])
    level = np.array([int(r[3]) for r in rows])
    assert np.array_equal(cyc, c.edge_cycle)
    assert np.array_equal(line, c.edge_line)
    assert np.array_equal(level, c.edge_level)
    assert (run_dir / "gyro.bin").read_bytes() == c.gyro_bytes()
    g = (run_dir / "gyro_bytes.csv").read_text().splitlines()
    assert g[:2] == ["# clock_hz=168000000", "cycle,value"]
    gb = np.array([[int(v) for v in r.split(",")] for r in g[2:]])
    assert np.array_equal(gb[:, 0], c.gyro_cycle) and np.array_equal(gb[:, 1], c.gyro_value)


def test_tum_truth_is_parseable_and_matches(run_dir: Path):
    c = World("paper-line-1.5", "harsh", seed=4).run(duration_s=9.0)
    tum = np.loadtxt(run_dir / "truth.tum", comments="#")
    assert tum.shape == (c.truth_cycle.size + 1, 8)
    assert np.allclose(tum[:-1, 0], c.truth_cycle / 168e6, atol=1e-9)
    assert np.allclose(tum[:-1, 1], c.truth_x_c_m, atol=1e-9)
    assert np.allclose(tum[:-1, 2], c.truth_y_c_m, atol=1e-9)
    assert tum[-1, 0] == pytest.approx(9.0) and tum[-1, 1] == pytest.approx(c.end.x_c_m, abs=1e-9)
    heading = 2 * np.arctan2(tum[:, 6], tum[:, 7])
    assert np.allclose(heading[:-1], c.truth_heading_rad, atol=1e-8)
    assert np.all(tum[:, 3:6] == 0)
    odo = np.loadtxt(run_dir / "truth_odometer.tum", comments="#")
    assert np.allclose(odo[:-1, 1], c.truth_x_r_m, atol=1e-9)
    facts = json.loads((run_dir / "world.json").read_text())
    assert facts["totals"]["edges"] == c.edge_cycle.size
    assert facts["true_calibration"]["k_x"] == pytest.approx(1.02)


def test_same_seed_gives_byte_identical_files(run_dir: Path, tmp_path: Path):
    again = tmp_path / "again"
    assert main(["world", *ARGS, "--out", str(again)]) == 0
    for name in FILES:
        assert (again / name).read_bytes() == (run_dir / name).read_bytes(), name


def _bad_profile(tmp_path: Path) -> Path:
    from importlib import resources

    text = resources.files("firmware_model.world.profiles").joinpath("paper.toml").read_text()
    data = tomllib.loads(text)
    assert "arw_dpsh = 0.012" in text
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace("arw_dpsh = 0.012", "arw_dpsh = 12.0"))
    assert data["gyro"]["arw_dpsh"] == 0.012
    return bad


@pytest.mark.parametrize(
    "extra",
    [
        ["--scenario", "no-such-scenario"],
        ["--scenario", "straight-x", "--speed", "9"],
        ["--scenario", "straight-x", "--hardware", "counts_per_rev_x=2"],
        ["--scenario", "straight-x", "--hardware", "nonsense=2"],
        ["--scenario", "straight-x", "--duration", "-1"],
        ["--scenario", "missing.toml"],
    ],
)
def test_bad_input_exits_2_with_one_line_and_writes_nothing(extra, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["world", *extra, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("opws world: error:") and "\n" not in err
    assert not out.exists()


def test_out_of_range_profile_file_is_refused(tmp_path, capsys):
    out = tmp_path / "out"
    bad = _bad_profile(tmp_path)
    code = main(["world", "--scenario", "straight-x", "--profile", str(bad), "--out", str(out)])
    assert code == 2
    err = capsys.readouterr().err
    assert "gyro.arw_dpsh" in err and "0..10 deg/sqrt(h)" in err and "12" in err
    assert not out.exists()


def test_scenarios_lists_one_line_each(capsys):
    assert main(["scenarios"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    names = [ln.split()[0] for ln in lines]
    assert "full-rate" in names and "paper-line-1.5" in names and len(names) == len(set(names))
    assert main(["scenarios", "--profiles"]) == 0
    assert "paper" in capsys.readouterr().out
