"""The one token bucket of the project: the agent's per-client link limits and the dashboard's
per-connection teleop limits are both this rule, so both are tested with a fake clock."""

from __future__ import annotations

import threading
import time
from typing import Callable


class TokenBucket:
    """At most ``rate`` takes per second on average, ``burst`` at once. ``clock`` returns
    seconds (monotonic); tests pass a fake one."""

    def __init__(self, rate: float, burst: float, clock: Callable[[], float] = time.monotonic):
        if rate <= 0 or burst < 1:
            raise ValueError("a token bucket needs a positive rate and a burst of at least 1")
        self.rate, self.burst, self.clock = rate, burst, clock
        self._tokens, self._at = burst, clock()
        self._lock = threading.Lock()  # teleop's handlers run on many threads

    def take(self) -> bool:
        """Use one token if there is one; False (nothing used) if the bucket is empty."""
        with self._lock:
            now = self.clock()
            self._tokens = min(self.burst, self._tokens + max(0.0, now - self._at) * self.rate)
            self._at = now
            if self._tokens >= 1:
                self._tokens -= 1
                return True
            return False
