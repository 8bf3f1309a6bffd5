"""The asyncio front: awaitable commands over the thread-based :class:`~host.Device`.

The reader thread stays the one place that touches the port; commands (which block until the
reply) run in the event loop's default executor, and ``async for pose in dev.poses()`` is woken
by the reader thread through ``call_soon_threadsafe``.

Example:
    >>> async def main() -> None:
    ...     async with await AsyncDevice.open("socket://127.0.0.1:5000") as dev:
    ...         await dev.set_pose(0.0, 0.0, 0.0)
    ...         async for pose in dev.poses(timeout=1.0):
    ...             print(pose.x_m)
"""

from __future__ import annotations

import asyncio
from collections.abc import Iterable
from typing import Any

from host._clock import ClockEstimate
from host._device import Device
from host._pose import DeviceInfo, Pose
from host._stats import DeviceStats
from host._subscription import PoseSubscription
from protocol.catalogue import ResetKind, StreamContent


class AsyncDevice:
    """An opened :class:`Device` with coroutine commands. Create with :meth:`open`."""

    def __init__(self, device: Device) -> None:
        self.device = device

    @classmethod
    async def open(cls, url: str, **options: Any) -> AsyncDevice:
        """Open ``url`` (the options of :class:`Device`) without blocking the event loop."""
        return cls(await asyncio.to_thread(Device, url, **options))

    async def close(self) -> None:
        await asyncio.to_thread(self.device.close)

    async def __aenter__(self) -> AsyncDevice:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    # ---- stream (no waiting involved) -------------------------------------------------------

    def poses(self, timeout: float | None = None, *, events: bool = False) -> PoseSubscription[Any]:
        """Subscribe to the poses from now on; use with ``async for``."""
        if events:
            return self.device.poses(timeout, events=True)
        return self.device.poses(timeout)

    def latest(self, max_age_s: float | None = None) -> Pose | None:
        return self.device.latest(max_age_s)

    def stats(self) -> DeviceStats:
        return self.device.stats()

    @property
    def info(self) -> DeviceInfo | None:
        return self.device.info

    @property
    def clock(self) -> ClockEstimate | None:
        return self.device.clock

    # ---- commands ---------------------------------------------------------------------------

    async def ping(self) -> float:
        return await asyncio.to_thread(self.device.ping)

    async def get_info(self) -> DeviceInfo:
        return await asyncio.to_thread(self.device.get_info)

    async def set_pose(self, x_m: float, y_m: float, heading_rad: float) -> None:
        await asyncio.to_thread(self.device.set_pose, x_m, y_m, heading_rad)

    async def reset(self, kind: ResetKind | int | str = ResetKind.POSE) -> None:
        await asyncio.to_thread(self.device.reset, kind)

    async def get_config(self, name: str | int) -> int | float | str:
        return await asyncio.to_thread(self.device.get_config, name)

    async def set_config(self, name: str | int, value: int | float | str) -> int | float | str:
        return await asyncio.to_thread(self.device.set_config, name, value)

    async def save_config(self) -> None:
        await asyncio.to_thread(self.device.save_config)

    async def set_stream(
        self, divider: int = 1, content: StreamContent | int | Iterable[str] = StreamContent.POSE
    ) -> None:
        await asyncio.to_thread(self.device.set_stream, divider, content)
