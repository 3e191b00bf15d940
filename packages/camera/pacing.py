"""When a viewer that is ready for a frame should get the newest one, and who sends it, for
both fan-outs."""

from __future__ import annotations

# Up to this many viewers of a camera, the robot link's stream thread (where stream callbacks
# run, never the thread that delivers drive acknowledgements) sends a new frame itself as it
# arrives: a hand-off to the writer thread per frame costs more than the sends (bench/RESULTS.md).
INLINE_MAX = 16


def send_from_stream_thread(round_lock, send_newest) -> bool:
    """Run a sending round in the stream thread, unless the writer thread is in one; True if the
    writer must still look (it was busy, or a viewer is still owed the frame)."""
    if not round_lock.acquire(blocking=False):
        return True
    try:
        return send_newest()
    finally:
        round_lock.release()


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
