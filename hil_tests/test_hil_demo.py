"""``opws demo`` end to end: the paper's line on the simulated board, driven closed loop; its
printed error is within the paper profile's bound and the files it writes are complete."""

from __future__ import annotations

import itertools
import math
import re
import subprocess
import sys
from pathlib import Path

import pytest
from hilbench import PROFILE_BOUNDS, REPO

pytestmark = pytest.mark.hil

END_M = (2.0, 2.0)
PATH_MM = 1000 * math.hypot(*END_M)
NUMBER = r"([-+]?\d+\.\d+)"


def _tum(path: Path) -> list[list[float]]:
    rows = []
    for line in path.read_text().splitlines():
        if line.startswith("#"):
            continue
        row = [float(v) for v in line.split()]
        assert len(row) == 8, f"{path.name}: {line!r} is not 't x y z qx qy qz qw'"
        rows.append(row)
    return rows


def _demo(out: Path, *args: str) -> str:
    """Run ``opws demo --out OUT ARGS`` as a user would; its stdout (exit 0 asserted)."""
    done = subprocess.run(
        [sys.executable, "-m", "tools.cli", "demo", "--out", str(out), *args],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, f"{done.stdout}\n{done.stderr}"
    assert "Traceback" not in done.stderr, done.stderr
    return done.stdout


def _error(text: str) -> tuple[float, float]:
    """The printed final error: (mm, % of the path)."""
    error = re.search(rf"error\s+{NUMBER} mm = {NUMBER} % of the (\d+) mm path", text)
    assert error is not None, text
    assert int(error[3]) == round(PATH_MM)
    return float(error[1]), float(error[2])


def test_demo_runs_the_papers_line_end_to_end(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    text = _demo(out)
    assert "moving" in text and "reached the end of the line" in text, text

    # The printed error, within the paper's calibrated bound (0.3 % of the path, Table 4).
    error_mm, error_pct = _error(text)
    assert math.isclose(error_pct, 100 * error_mm / PATH_MM, abs_tol=0.001)
    bound = PROFILE_BOUNDS["paper"]
    assert error_mm <= 1000 * bound.position_bound_m(PATH_MM / 1000), text
    assert error_pct <= 0.3, f"error {error_pct} % above the paper's 0.3 %"

    est = re.search(rf"estimated pose\s+x\s+{NUMBER} mm\s+y\s+{NUMBER} mm", text)
    true = re.search(rf"true pose\s+x\s+{NUMBER} mm\s+y\s+{NUMBER} mm", text)
    assert est is not None and true is not None, text
    assert math.isclose(
        math.hypot(float(est[1]) - float(true[1]), float(est[2]) - float(true[2])),
        error_mm,
        abs_tol=0.02,
    ), "the printed error is not the distance between the printed poses"
    # The demo holds the end until its estimate has arrived (within 2 mm), even when a busy
    # machine makes the host read its poses late: the robot ends at the end of the line.
    assert math.dist((float(est[1]), float(est[2])), (2000.0, 2000.0)) <= 2.0, text
    assert math.dist((float(true[1]), float(true[2])), (2000.0, 2000.0)) < 20.0, text
    link = re.search(r"link\s+(\d+) poses at (\d+) Hz, lost (\d+)", text)
    assert link is not None and int(link[1]) > 3000 and int(link[3]) == 0, text
    assert re.search(r"CPU load \d+\.\d+ %", text), text

    # The files: the figure, both trajectories, the report.
    png = (out / "trajectory.png").read_bytes()
    assert png.startswith(b"\x89PNG\r\n\x1a\n") and len(png) > 10_000
    estimate, truth = _tum(out / "estimate.tum"), _tum(out / "truth.tum")
    for rows in (estimate, truth):
        assert len(rows) > 1000
        assert all(b[0] > a[0] for a, b in itertools.pairwise(rows)), "time order"
        assert all(math.isclose(math.hypot(*r[4:]), 1.0, abs_tol=1e-6) for r in rows)
    # The truth covers the estimate's span (its samples come every 1 ms or so).
    assert truth[0][0] - estimate[0][0] < 0.01 and estimate[-1][0] - truth[-1][0] < 0.01
    last = estimate[-1]
    assert math.isclose(1000 * last[1], float(est[1]), abs_tol=0.01)
    assert math.isclose(1000 * last[2], float(est[2]), abs_tol=0.01)
    report = (out / "report.md").read_text()
    assert f"{error_mm:.2f} mm" in report and "trajectory.png" in report

    # The demo's board (opws serve) stopped and took its pty with it.
    board = re.search(r"board: (\S+)", text)
    assert board is not None, text
    assert not Path(board[1]).parent.exists(), f"the demo's board left {board[1]} behind"


@pytest.mark.slow
@pytest.mark.parametrize(
    ("args", "bound_pct", "source"),
    [
        (("--speed-mps", "1.5"), 0.3, "Table 4, calibrated"),
        (("--calibration", "identity"), 1.5, "Table 3, before calibration"),
    ],
    ids=["1.5-mps", "uncalibrated"],
)
def test_demo_variants_within_the_papers_errors(
    tmp_path: Path, args: tuple[str, ...], bound_pct: float, source: str
) -> None:
    """The paper's other runs: the line at 1.5 m/s, and a board left at its nominal factory
    calibration, whose error the paper gives as 1.5 % before calibration."""
    _, error_pct = _error(_demo(tmp_path / "demo", *args))
    assert error_pct <= bound_pct, f"{error_pct} % above {bound_pct} % ({source})"
