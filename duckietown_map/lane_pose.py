"""Where a pose is relative to the lanes: the reference's "lane pose".

A world pose is projected on the centre line of each lane of the tile under it: the
centre-line frame that has the point straight to its left or right. In that frame, ``lateral``
is the point's offset (left positive), ``relative_heading`` the pose's heading, and
``along_lane`` is the centre-line distance of the frame from the lane's start.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from . import se2
from .gd1 import DuckietownMap
from .lanes import LaneSegment
from .se2 import Pose

_EDGE = 1e-9  # relative tolerance for "on the edge of a tile"

@dataclass(frozen=True)
class LanePose:
    segment: LaneSegment
    along_lane: float  # metres from the lane's start; negative before it, > length after it
    lateral: float  # metres from the right lane's centre line, left positive
    relative_heading: float  # radians in (-pi, pi]: the pose's heading minus the lane's
    center: Pose  # the centre-line frame the pose projects onto

    @property
    def tile(self) -> tuple[int, int]:
        return self.segment.tile.i, self.segment.tile.j

    @property
    def lateral_inside(self) -> bool:
        return abs(self.lateral) <= self.segment.width / 2

    @property
    def along_inside(self) -> bool:
        return 0.0 <= self.along_lane < self.segment.length

    @property
    def inside(self) -> bool:
        return self.lateral_inside and self.along_inside

    @property
    def correct_direction(self) -> bool:
        return abs(self.relative_heading) <= math.pi / 2

    @property
    def valid(self) -> bool:
        """In the lane and facing its way: what the metrics count as driving in the lane."""
        return self.inside and self.correct_direction


def _in_frame(frame: Pose, x: float, y: float) -> tuple[float, float]:
    c, s = math.cos(frame.theta), math.sin(frame.theta)
    dx, dy = x - frame.x, y - frame.y
    return c * dx + s * dy, -s * dx + c * dy


def project(segment: LaneSegment, x: float, y: float, yaw: float) -> LanePose:
    """The lane pose of world pose (x, y, yaw) relative to one lane."""
    eps = _EDGE * segment.width  # rounding at a tile edge must not open a gap between two lanes
    ahead_of_start, _ = _in_frame(segment.start, x, y)
    past_end, _ = _in_frame(segment.end, x, y)
    if ahead_of_start < -eps or past_end > eps:
        # Before the lane or after it: along its extension straight out of the end pose.
        frame, offset = (segment.start, 0.0) if ahead_of_start < 0 else (segment.end, segment.length)
        along, lateral = _in_frame(frame, x, y)
        return LanePose(segment, offset + along, lateral, se2.wrap_angle(yaw - frame.theta), frame)
    best = None
    offset = 0.0
    for arc in segment.arcs:
        a = arc.locate(x, y)
        outside = max(-a, a - 1.0, 0.0)  # 0 when the point is beside this piece
        a = min(1.0, max(0.0, a))
        frame = arc.pose_at(a)
        along, lateral = _in_frame(frame, x, y)
        key = (outside, abs(lateral))
        if best is None or key < best[0]:
            best = key, offset + a * arc.length + (along if outside else 0.0), lateral, frame
        offset += arc.length
    _, along, lateral, frame = best
    # On the seam between two lanes the point belongs to the one starting there (0 <= along < length).
    if -eps < along < 0:
        along = 0.0
    elif abs(along - segment.length) < eps:
        along = segment.length
    return LanePose(segment, along, lateral, se2.wrap_angle(yaw - frame.theta), frame)


def lane_poses(m: DuckietownMap, x: float, y: float, yaw: float) -> list[LanePose]:
    """The pose relative to every lane of the tile(s) under (x, y); empty off the road.

    A point on the edge between two tiles is on both (as in duckietown-world), so the end of
    one lane and the start of the next are both found whichever way the division rounds.
    """
    eps = _EDGE
    cols = {math.floor(x / m.tile_size - eps), math.floor(x / m.tile_size + eps)}
    rows = {math.floor(y / m.tile_size - eps), math.floor(y / m.tile_size + eps)}
    return [project(s, x, y, yaw) for i in sorted(cols) for j in sorted(rows) for s in m.lanes.lanes_on(i, j)]


def lane_pose(m: DuckietownMap, x: float, y: float, yaw: float) -> LanePose | None:
    """The lane the pose is in, or the nearest miss; None off the road.

    Among valid lane poses (in the lane, facing its way) the one with the smallest
    |relative_heading| wins, as in duckietown-world (it matters on intersections, where lanes
    overlap). With none valid: one inside a lane (e.g. facing the wrong way), then the nearest.
    """
    candidates = lane_poses(m, x, y, yaw)
    if not candidates:
        return None
    return min(candidates, key=lambda lp: (not lp.valid, not lp.inside,
                                           abs(lp.relative_heading) if lp.valid else abs(lp.lateral)))
