"""When a viewer that is ready for a frame should get the newest one, for both fan-outs."""

from __future__ import annotations


class FramePacer:
    """Tracks the camera's frame interval (smoothed) and when its newest frame arrived."""

    def __init__(self, interval: float = 1 / 30):
        self.interval = interval
        self.newest_at = 0.0  # monotonic

    def arrived(self, now: float) -> None:
        if self.newest_at:
            self.interval += 0.1 * (min(now - self.newest_at, 1.0) - self.interval)
        self.newest_at = now

    def wait_for_next(self, now: float, first: bool) -> bool:
        """A slow viewer that became ready late waits for the next frame when that frame is
        closer than the newest one is old: what it shows is then fresher."""
        waited = now - self.newest_at
        return not first and self.interval / 2 < waited < 2 * self.interval
