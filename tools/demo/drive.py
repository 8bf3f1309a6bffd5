"""The closed-loop run: wait for READY, set the start pose, track the line, hold, read out."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import IO, Any

from host import Device, DeviceStats, Pose, PoseSubscription
from host.control import PathTracker
from protocol import StatusFlag
from tools.demo.board import BoardError, LineClient

READY_TIMEOUT_S = 30.0
RUN_TIMEOUT_S = 60.0
SETTLE_S = 0.5  # the least time the end pose is held (the base's motor lag settles)
#: The run has arrived once the estimate stays this close to the path's end (m) ...
ARRIVE_TOLERANCE_M = 0.002
#: ... for this long (s of device time), or at the latest after SETTLE_MAX_S of holding.
ARRIVE_HOLD_S = 0.2
SETTLE_MAX_S = 5.0
COMMAND_PERIOD_S = 0.01  # the tracker runs at 100 Hz, as a robot's motion loop would
#: Flags that make a pose untrustworthy: the demo stops rather than drive on them.
FAULTS = (
    StatusFlag.GYRO_TIMEOUT
    | StatusFlag.GYRO_STATUS
    | StatusFlag.ENC_X_FAULT
    | StatusFlag.ENC_Y_FAULT
)


@dataclass
class DemoRun:
    """What the run produced.

    Attributes:
        poses: every pose received from the set_pose on, in order.
        truth: the truth samples of the side channel.
        t_begin_s: device time of the first pose of the run.
        t_motion_s: time from the first command to the end of the line, s.
        board: the board's last figures (CPU load, lost edges ...).
        stats: the host library's link statistics.
        device: identity and versions of the board.
    """

    poses: list[Pose]
    truth: list[dict[str, Any]]
    t_begin_s: float
    t_motion_s: float
    board: dict[str, Any]
    stats: DeviceStats
    device: Any


class Progress:
    """One status line: redrawn in place on a terminal, else printed at most twice a second."""

    def __init__(self, out: IO[str]) -> None:
        self.out = out
        self.tty = out.isatty()
        self._last = -1.0
        self._text = ""

    def show(self, text: str, final: bool = False) -> None:
        now = time.monotonic()
        if not final and (now - self._last < (0.1 if self.tty else 0.5) or text == self._text):
            return
        self._last, self._text = now, text
        if self.tty:
            self.out.write("\r" + text.ljust(110) + ("\n" if final else ""))
        else:
            self.out.write(text + "\n")
        self.out.flush()


def _send(drive: LineClient, tracker: PathTracker, pose: Pose) -> None:
    cmd = tracker.update(pose.x_m, pose.y_m, pose.heading_rad, pose.t_device_s)
    drive.send({"vx_mps": cmd.vx_mps, "vy_mps": cmd.vy_mps, "omega_radps": cmd.omega_radps})


def _hold_end(
    sub: PoseSubscription[Pose],
    drive: LineClient,
    tracker: PathTracker,
    poses: list[Pose],
    end: tuple[float, float],
    next_command: float,
) -> None:
    """Hold the end pose until the robot has arrived, as a robot's motion loop would.

    A base that lags its commands, or a host that reads its poses late (a busy robot
    computer), overshoots the end; the tracker's hold brings it back. The hold lasts at least
    SETTLE_S and ends once the estimate has stayed within ARRIVE_TOLERANCE_M of the end for
    ARRIVE_HOLD_S (device time), or after SETTLE_MAX_S whatever the distance.
    """
    t_done = poses[-1].t_device_s
    near_since: float | None = None
    while True:
        pose = sub.get()
        poses.append(pose)
        t = pose.t_device_s
        if math.dist((pose.x_m, pose.y_m), end) <= ARRIVE_TOLERANCE_M:
            near_since = t if near_since is None else near_since
        else:
            near_since = None
        arrived = near_since is not None and t - near_since >= ARRIVE_HOLD_S
        if t - t_done >= SETTLE_MAX_S or (arrived and t - t_done >= SETTLE_S):
            return
        if t >= next_command:
            next_command = t + COMMAND_PERIOD_S
            _send(drive, tracker, pose)


def run_line(
    dev: Device, truth: LineClient, drive: LineClient, tracker: PathTracker, out: IO[str]
) -> DemoRun:
    """Drive ``tracker``'s path on the board's own poses; see the module docstring."""
    progress = Progress(out)
    deadline = time.monotonic() + READY_TIMEOUT_S
    with dev.poses(timeout=2.0) as sub:
        while (pose := sub.get()).state.name != "READY":
            progress.show(f"  board {pose.state.name}: estimating the gyro bias, robot still")
            if time.monotonic() > deadline:
                raise BoardError("the board did not become ready")
    # The start pose is known, as with the paper's mechanical bracket: tell the board.
    samples = truth.truth()
    if not samples:
        raise BoardError("no ground truth from the simulated board")
    start = samples[-1]
    end = tracker.segments[-1].end
    total = math.dist((start["x_m"], start["y_m"]), end)
    poses: list[Pose] = []
    next_command = -math.inf
    deadline = time.monotonic() + RUN_TIMEOUT_S
    with dev.poses(timeout=2.0) as sub:
        dev.set_pose(start["x_m"], start["y_m"], start["heading_rad"])
        while not (poses and poses[-1].status & StatusFlag.POSE_SET):
            poses = [sub.get()]  # the first pose in the new frame carries POSE_SET
        t_begin = poses[0].t_device_s
        while not tracker.done:
            pose = sub.get()
            if pose.flags & FAULTS or pose.state.name != "READY":
                raise BoardError(f"the board reports {pose.status_text}")
            poses.append(pose)
            if pose.t_device_s >= next_command:
                next_command = pose.t_device_s + COMMAND_PERIOD_S
                _send(drive, tracker, pose)
                done = 1 - min(1.0, math.dist((pose.x_m, pose.y_m), end) / total)
                progress.show(
                    f"  moving {pose.t_device_s - t_begin:5.2f} s  x {pose.x_m:+.4f} m  "
                    f"y {pose.y_m:+.4f} m  heading {math.degrees(pose.heading_rad):+6.2f}°  "
                    f"cross-track {1000 * tracker.cross_track_m:+6.2f} mm  "
                    f"[{'#' * round(20 * done):<20}] {100 * done:3.0f}%"
                )
            if time.monotonic() > deadline:
                raise BoardError("the robot did not reach the end of the path in time")
        t_motion = poses[-1].t_device_s - t_begin
        _hold_end(sub, drive, tracker, poses, end, next_command)
    drive.send({"vx_mps": 0.0, "vy_mps": 0.0, "omega_radps": 0.0})
    progress.show(f"  reached the end of the line after {t_motion:.2f} s", final=True)
    time.sleep(0.05)  # the last truth samples are on their way
    return DemoRun(
        poses, truth.truth(), t_begin, t_motion, dict(truth.board), dev.stats(), dev.info
    )
