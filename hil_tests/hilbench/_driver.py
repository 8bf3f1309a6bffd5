"""The driver: makes things happen on the board, as a robot program would.

Commands go through the host library (:class:`host.Device`); motion goes through the drive
side channel, closed loop on the board's own poses with the paper's tracker
(:class:`host.control.PathTracker`), as ``opws demo`` does.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import host
from hilbench._monitor import WAIT_TIMEOUT_S, PoseMonitor
from hilbench._side import DriveClient, TruthMonitor
from host.control import Line, PathTracker
from protocol import StatusFlag

#: The tracker's command period, in device time (a robot's motion loop runs at 100 Hz), s.
COMMAND_PERIOD_S = 0.01


@dataclass(frozen=True)
class PathRun:
    """A driven path: the index of its first pose in the monitor, and its device-time span."""

    first_index: int
    last_index: int
    t_start_s: float
    t_end_s: float


class Driver:
    """Drives the board under test.

    Args:
        dev: the host library's device.
        monitor: the monitor attached to ``dev`` (the driver reads poses from it).
        drive: the drive side channel.
        truth: the truth side channel (for the start pose, as the paper's bracket gives it).
    """

    def __init__(
        self, dev: host.Device, monitor: PoseMonitor, drive: DriveClient, truth: TruthMonitor
    ) -> None:
        self.dev = dev
        self.monitor = monitor
        self.drive = drive
        self.truth = truth

    def wait_ready(self, timeout_s: float = WAIT_TIMEOUT_S) -> host.Pose:
        """The first READY pose (bias estimation done)."""
        return self.monitor.wait_ready(timeout_s=timeout_s)

    def set_pose_to_truth(self, timeout_s: float = WAIT_TIMEOUT_S) -> tuple[int, host.Pose]:
        """Tell the board its true pose (the robot is still) and return the first pose of the
        new frame (it carries POSE_SET) with its monitor index."""
        start = self.monitor.count
        now = self.truth.latest()
        if now is None:
            now = self.truth.wait_for(0.0, timeout_s)
        self.dev.set_pose(now.x_m, now.y_m, now.heading_rad)
        return self.monitor.wait_pose(
            lambda p: bool(p.flags & StatusFlag.POSE_SET), start, timeout_s, "a POSE_SET pose"
        )

    def run_path(
        self,
        tracker: PathTracker,
        settle_s: float = 0.2,
        max_device_s: float = 10.0,
        timeout_s: float = 120.0,
    ) -> PathRun:
        """Track ``tracker``'s path on the board's poses through the drive channel, hold the
        end for ``settle_s`` of device time, then command zero velocity.

        The run also ends after ``max_device_s`` of device time: a host that lags its stream
        (a loaded machine) closes the loop late, and a late loop may circle the end of the
        path for ever. Callers judge what was driven (the distance the truth travelled).

        Raises:
            MonitorTimeout: the stream stopped.
            AssertionError: the run took more than ``timeout_s`` of wall time.
        """
        k, pose = self.monitor.wait_newest(self.monitor.count)
        first, t_start = k, pose.t_device_s
        next_command = -math.inf
        settle_until = t_start + max_device_s
        deadline = time.monotonic() + timeout_s
        while pose.t_device_s < settle_until:
            if pose.t_device_s >= next_command:
                next_command = pose.t_device_s + COMMAND_PERIOD_S
                cmd = tracker.update(pose.x_m, pose.y_m, pose.heading_rad, pose.t_device_s)
                self.drive.velocity(cmd.vx_mps, cmd.vy_mps, cmd.omega_radps)
            if tracker.done:
                settle_until = min(settle_until, pose.t_device_s + settle_s)
            if time.monotonic() > deadline:
                raise AssertionError(f"the path was not done in {timeout_s:g} s: {pose}")
            k, pose = self.monitor.wait_newest(k + 1)
        self.drive.halt()
        return PathRun(first, k, t_start, pose.t_device_s)

    def drive_line(
        self,
        dx_m: float,
        dy_m: float,
        turn_rad: float = 0.0,
        speed_mps: float = 0.5,
        settle_s: float = 0.2,
    ) -> PathRun:
        """Drive a straight line of (dx_m, dy_m) from the latest pose, turning by
        ``turn_rad`` on the way (formula (9) of the paper)."""
        _, pose = self.monitor.wait_newest(max(0, self.monitor.count - 1))
        start = (pose.x_m, pose.y_m)
        end = (start[0] + dx_m, start[1] + dy_m)
        heading = pose.heading_rad + turn_rad
        tracker = PathTracker([Line(start, end, heading)], speed_mps=speed_mps)
        return self.run_path(tracker, settle_s)
