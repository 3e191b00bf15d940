"""The Duckietown lane-following metrics of one episode, from its pose log.

A pose log is a sequence of (t, x, y, yaw): seconds, metres (world frame), radians. Step k runs
from sample k to sample k + 1; what is "integrated" is the left Riemann sum over steps (the value
at sample k times t[k+1] - t[k]), as in duckietown-world. Definitions: docs/metrics.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable, Sequence

import numpy as np

from .gd1 import DuckietownMap
from .lane_pose import LanePose, lane_poses

METRIC_KEYS = ("survival_time", "driven_any", "driven_lanedir", "driven_lanedir_consec",
               "deviation-center-line", "deviation-heading", "in-drivable-lane")
METRIC_UNITS = {"survival_time": "s", "driven_any": "m", "driven_lanedir": "m", "driven_lanedir_consec": "m",
         "deviation-center-line": "m*s", "deviation-heading": "rad*s", "in-drivable-lane": "s"}


class PoseLogError(ValueError):
    """A pose log that cannot be scored; the message names the row and the reason."""


def validated_log(log: Iterable[Sequence[float]]) -> np.ndarray:
    """The log as an (n, 4) float array, or PoseLogError naming the first bad row."""
    try:
        arr = np.asarray(list(log), dtype=float)
    except (TypeError, ValueError) as exc:
        raise PoseLogError(f"pose log: every row must be 4 numbers (t, x, y, yaw): {exc}") from exc
    if arr.ndim != 2 or arr.shape[1] != 4 or len(arr) == 0:
        raise PoseLogError(f"pose log: expected rows of (t, x, y, yaw), got an array of shape {arr.shape}")
    bad = np.flatnonzero(~np.isfinite(arr).all(axis=1))
    if bad.size:
        raise PoseLogError(f"pose log row {bad[0]}: {arr[bad[0]].tolist()} is not all finite")
    back = np.flatnonzero(np.diff(arr[:, 0]) <= 0)
    if back.size:
        k = back[0] + 1
        raise PoseLogError(f"pose log row {k}: time {arr[k, 0]} is not after the previous {arr[k - 1, 0]}")
    return arr


def valid_lane_poses(m: DuckietownMap, x: float, y: float, yaw: float) -> list[LanePose]:
    """The valid lane poses of a pose, best first (smallest |relative_heading|, as duckietown-world)."""
    return sorted((lp for lp in lane_poses(m, x, y, yaw) if lp.valid), key=lambda lp: abs(lp.relative_heading))


@dataclass(frozen=True)
class EpisodeMetrics:
    survival_time: float  # s
    driven_any: float  # m
    driven_lanedir: float  # m
    driven_lanedir_consec: float  # m
    deviation_center_line: float  # m*s
    deviation_heading: float  # rad*s
    in_drivable_lane: float  # s (time NOT in a drivable lane, as the reference names it)
    tile_size: float  # m, to convert deviation_center_line to the reference's tile-units*s

    @property
    def deviation_center_line_tiles(self) -> float:
        """deviation-center-line in duckietown-world's unit, tile-units*s."""
        return self.deviation_center_line / self.tile_size

    def as_dict(self) -> dict[str, float]:
        """The metrics under the Duckietown challenges' names."""
        return {key: getattr(self, key.replace("-", "_")) for key in METRIC_KEYS}


@dataclass(frozen=True)
class MetricSeries:
    """Per-step increments of every metric, for plots over time."""

    t: np.ndarray  # (n,) sample times
    increments: dict[str, np.ndarray]  # key -> (n - 1,) the step's contribution
    tile_size: float

    def cumulative(self, key: str) -> np.ndarray:
        """(n,) the metric's running total at each sample time, 0 at the first."""
        return np.concatenate([[0.0], np.cumsum(self.increments[key])])

    def totals(self) -> EpisodeMetrics:
        sums = {key.replace("-", "_"): float(np.sum(self.increments[key])) for key in METRIC_KEYS}
        return EpisodeMetrics(**sums, tile_size=self.tile_size)


def metric_series(m: DuckietownMap, log: Iterable[Sequence[float]]) -> MetricSeries:
    arr = validated_log(log)
    n = len(arr)
    inc = {key: np.zeros(max(n - 1, 0)) for key in METRIC_KEYS}
    first_lane: dict[tuple[int, int], str] = {}  # tile -> id of the lane first counted there
    for k in range(n - 1):
        t0, x0, y0, yaw0 = arr[k]
        t1, x1, y1, _ = arr[k + 1]
        dt = t1 - t0
        inc["survival_time"][k] = dt
        inc["driven_any"][k] = math.hypot(x1 - x0, y1 - y0)
        valid = valid_lane_poses(m, x0, y0, yaw0)
        if not valid:
            inc["in-drivable-lane"][k] = dt
            continue
        inc["deviation-center-line"][k] = abs(valid[0].lateral) * dt
        inc["deviation-heading"][k] = abs(valid[0].relative_heading) * dt
        forward = [_forward(lp, x1, y1) for lp in valid]
        inc["driven_lanedir"][k] = max(forward)
        # Only the lane first counted on a tile counts there again (so turning round on a tile
        # earns nothing); "first" is the best valid lane pose on arriving, as in duckietown-world.
        counted = [ds for lp, ds in zip(valid, forward)
                   if first_lane.setdefault(lp.tile, lp.segment.id) == lp.segment.id]
        inc["driven_lanedir_consec"][k] = max(counted, default=0.0)
    return MetricSeries(arr[:, 0].copy(), inc, m.tile_size)


def _forward(lp: LanePose, x1: float, y1: float) -> float:
    """How far (x1, y1) lies ahead of the step's start along the lane direction there."""
    c = lp.center
    return (x1 - c.x) * math.cos(c.theta) + (y1 - c.y) * math.sin(c.theta)


def episode_metrics(m: DuckietownMap, log: Iterable[Sequence[float]]) -> EpisodeMetrics:
    """The lane-following metrics of a pose log [(t, x, y, yaw), ...] on map ``m``."""
    return metric_series(m, log).totals()


def leaves_road_at(m: DuckietownMap, log: Iterable[Sequence[float]]) -> float | None:
    """The first sample time whose position is off every drivable tile (an episode's end), or None."""
    for t, x, y, _ in validated_log(log):
        tile = m.tile_at(x, y)
        if tile is None or not tile.drivable:
            return float(t)
    return None
