"""Mean position and orientation deviation (MPD, MOD) of a trajectory (DUCKIENet's repeatability metrics).

A trajectory's lane profile gives, at each in-lane sample, its progress (centre-line distance
from its first in-lane sample), lateral offset and relative heading. Two profiles are compared at
the same progress: both are resampled on a common grid of progress and the differences averaged.
Definitions and a worked example: docs/metrics.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable, Sequence

import numpy as np

from .gd1 import DuckietownMap
from .lane_pose import LanePose
from .metrics import valid_lane_poses, validated_log


class DeviationError(ValueError):
    """Trajectories that cannot be compared (too little of them in a lane, or no common stretch)."""


@dataclass(frozen=True)
class LaneProfile:
    t: np.ndarray  # s, sample times
    progress: np.ndarray  # m along the lane centre line, 0 at the first in-lane sample; increasing
    lateral: np.ndarray  # m, left positive
    heading: np.ndarray  # rad, relative to the lane
    first: LanePose  # the lane pose of the first in-lane sample, to align two profiles


@dataclass(frozen=True)
class Deviation:
    mpd: float  # m: mean lateral difference, left positive
    mod: float  # degrees: mean heading difference, counter-clockwise positive
    mpd_std: float  # m: standard deviation of the lateral difference along the trajectory
    mod_std: float  # degrees
    length: float  # m of lane over which the two were compared
    samples: int  # grid points compared


def _progress_step(m: DuckietownMap, a: LanePose, b: LanePose, xb: float, yb: float) -> float:
    """Centre-line distance from lane pose ``a`` to ``b`` (negative when ``b`` is behind)."""
    if a.segment.id == b.segment.id:
        return b.along_lane - a.along_lane
    if m.lanes.follows(a.segment, b.segment):
        return (a.segment.length - a.along_lane) + b.along_lane
    if m.lanes.follows(b.segment, a.segment):
        return -((b.segment.length - b.along_lane) + a.along_lane)
    # Not adjacent lanes (overlapping lanes of an intersection, or a skipped tile): the
    # displacement along the lane direction at a.
    c = a.center
    return (xb - c.x) * math.cos(c.theta) + (yb - c.y) * math.sin(c.theta)


def lane_profile(m: DuckietownMap, log: Iterable[Sequence[float]]) -> LaneProfile:
    """The in-lane samples of a pose log that reach new progress, with their lateral and heading.

    Samples outside a valid lane pose are left out; so is a sample that is not further along
    than every earlier one (after backing up, only the first pass over each point counts).
    """
    arr = validated_log(log)
    rows, prev, s, reached = [], None, 0.0, -math.inf
    for t, x, y, yaw in arr:
        valid = valid_lane_poses(m, x, y, yaw)
        if not valid:
            continue
        lp = valid[0]
        if prev is not None:
            s += _progress_step(m, prev, lp, x, y)
        prev = lp
        if s > reached:
            reached = s
            rows.append((t, s, lp.lateral, lp.relative_heading, lp))
    if len(rows) < 2:
        raise DeviationError(f"a trajectory needs at least 2 in-lane samples along the lane, it has {len(rows)}")
    t, progress, lateral, heading, lps = zip(*rows)
    return LaneProfile(np.array(t), np.array(progress), np.array(lateral), np.array(heading), lps[0])


def _offset(m: DuckietownMap, reference: LanePose, trajectory: LanePose) -> float:
    """Where the trajectory's first in-lane sample lies along the reference's profile."""
    if reference.segment.id == trajectory.segment.id:
        return trajectory.along_lane - reference.along_lane
    if m.lanes.follows(reference.segment, trajectory.segment):
        return (reference.segment.length - reference.along_lane) + trajectory.along_lane
    if m.lanes.follows(trajectory.segment, reference.segment):
        return -((trajectory.segment.length - trajectory.along_lane) + reference.along_lane)
    raise DeviationError(f"the trajectories start on lanes {reference.segment.id} and {trajectory.segment.id}, "
                         "which are not the same or adjacent: no common progress to compare at")


def mpd_mod(m: DuckietownMap, log: Iterable[Sequence[float]], reference: Iterable[Sequence[float]] | None = None,
            step: float = 0.01) -> Deviation:
    """MPD (m) and MOD (degrees) of ``log`` against ``reference``, or against the lane centre.

    Both profiles are linearly interpolated at progress s = s0, s0 + step, ... over the stretch
    both cover; MPD = mean(lateral - lateral_ref), MOD = mean(heading - heading_ref) in degrees.
    With no reference the reference is the lane centre line (lateral 0, heading 0).
    """
    if not step > 0:
        raise DeviationError(f"step must be a positive number of metres, not {step!r}")
    own = lane_profile(m, log)
    if reference is None:
        lo, hi = own.progress[0], own.progress[-1]
        grid = lo + step * np.arange(int(math.floor((hi - lo) / step + 1e-9)) + 1)
        ref_lat = ref_head = np.zeros_like(grid)
    else:
        ref = lane_profile(m, reference)
        progress = own.progress + _offset(m, ref.first, own.first)
        lo, hi = max(progress[0], ref.progress[0]), min(progress[-1], ref.progress[-1])
        if hi <= lo:
            raise DeviationError("the trajectory and the reference cover no common stretch of lane")
        grid = lo + step * np.arange(int(math.floor((hi - lo) / step + 1e-9)) + 1)
        ref_lat = np.interp(grid, ref.progress, ref.lateral)
        ref_head = np.interp(grid, ref.progress, ref.heading)
        own = LaneProfile(own.t, progress, own.lateral, own.heading, own.first)
    d_lat = np.interp(grid, own.progress, own.lateral) - ref_lat
    d_head = np.degrees(np.interp(grid, own.progress, own.heading) - ref_head)
    return Deviation(float(d_lat.mean()), float(d_head.mean()), float(d_lat.std()), float(d_head.std()),
                     float(grid[-1] - grid[0]), len(grid))
