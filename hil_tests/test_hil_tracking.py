"""The estimate tracks the truth within the profile's bound while the base is driven, on every
link: a short line driven closed loop through the drive channel with the paper's tracker, the
poses compared with the truth channel."""

from __future__ import annotations

import pytest
from hilbench import (
    PROFILE_BOUNDS,
    HostSession,
    Scoreboard,
    StartBoard,
    TruthReference,
    score_tracking,
)

pytestmark = pytest.mark.hil


def test_estimate_tracks_truth_within_the_profile_bound(session: HostSession) -> None:
    driver, monitor = session.driver, session.monitor
    driver.wait_ready()
    first, _ = driver.set_pose_to_truth()
    run = driver.drive_line(0.25, 0.15, turn_rad=0.4, speed_mps=0.5)
    session.truth.wait_for(run.t_end_s)
    poses = monitor.poses(first)[: run.last_index - first + 1]
    sb = Scoreboard(f"tracking on {session.board.link}")
    errors = score_tracking(
        sb, poses, TruthReference(session.truth.samples()), PROFILE_BOUNDS["ideal"]
    )
    sb.at_most(0.25, errors.travelled_m, "distance travelled (m): the base did not move")
    print(sb.report())
    sb.assert_clean()


def test_paper_profile_estimate_within_the_papers_calibrated_error(start: StartBoard) -> None:
    board = start("pty", profile="paper", seed=3)
    with HostSession(board) as session:
        driver, monitor = session.driver, session.monitor
        driver.wait_ready()
        first, _ = driver.set_pose_to_truth()
        run = driver.drive_line(0.5, 0.5, turn_rad=0.3, speed_mps=0.8)
        session.truth.wait_for(run.t_end_s)
        poses = monitor.poses(first)[: run.last_index - first + 1]
        sb = Scoreboard("tracking, paper profile, on pty")
        errors = score_tracking(
            sb, poses, TruthReference(session.truth.samples()), PROFILE_BOUNDS["paper"]
        )
        sb.at_most(0.6, errors.travelled_m, "distance travelled (m): the base did not move")
        print(sb.report())
        sb.assert_clean()
