"""The lane graph of a map: the right-hand lanes of every drivable tile.

Each lane is a chain of control poses (from the reference geometry, in a unit tile centred at
the origin with x east) and its centre line between two control poses is the SE(2) geodesic
q(a) = q0 exp(a log(q0^-1 q1)), a in [0, 1]: a circular arc (or a straight line) along which
the frame turns at a constant rate. Its length is |(vx, vy)| of that log, scaled to metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING

from . import se2
from .gd1 import LANE_WIDTH, Tile
from .se2 import Pose

if TYPE_CHECKING:
    from .gd1 import DuckietownMap

_D = math.radians
# Control poses (x, y, heading) of the three ways through a tile, in tile units.
LANE_TEMPLATES = {
    "go_straight": ((-0.5, -0.22, 0.0), (0.5, -0.22, 0.0)),
    "go_right": ((-0.5, -0.22, 0.0), (-0.30, -0.30, _D(-45)), (-0.22, -0.5, _D(-90))),
    "go_left": ((-0.5, -0.22, 0.0), (0.0, 0.0, _D(45)), (0.22, 0.5, _D(90))),
}
# Each drivable kind: its lanes as (template, rotation in degrees) at orientation E.
TILE_LANES = {
    "straight": (("go_straight", 0), ("go_straight", 180)),
    "curve_right": (("go_right", 0), ("go_left", 90)),
    "curve_left": (("go_right", 270), ("go_left", 0)),  # curve_right turned by 270 degrees
    "4way": tuple((way, rot) for rot in (0, 90, 180, 270) for way in ("go_right", "go_left", "go_straight")),
    "3way_left": (("go_straight", 0), ("go_left", 0), ("go_left", -90), ("go_right", -90),
                  ("go_right", 180), ("go_straight", 180)),
    "3way_right": (("go_straight", 180), ("go_left", 180), ("go_left", 90), ("go_right", 90),
                   ("go_right", 0), ("go_straight", 0)),  # 3way_left turned by 180 degrees
}


@dataclass(frozen=True)
class Arc:
    """One constant-curvature piece of a centre line, between two control poses (world, metres)."""

    start: Pose
    end: Pose

    @cached_property
    def twist(self) -> se2.Twist:
        return se2.log(se2.relative(self.start, self.end))

    @cached_property
    def length(self) -> float:
        v = self.twist
        return math.hypot(v.vx, v.vy)

    def pose_at(self, a: float) -> Pose:
        v = self.twist
        return se2.compose(self.start, se2.exp(se2.Twist(a * v.vx, a * v.vy, a * v.omega)))

    def locate(self, x: float, y: float) -> float:
        """The parameter ``a`` whose centre-line frame has (x, y) on its lateral axis.

        That is the reference's projection (the point lies straight left or right of the
        frame); ``a`` may fall outside [0, 1] when the point is beside another piece.
        """
        v, (x0, y0, th0) = self.twist, self.start
        if abs(v.omega) < 1e-12:  # straight: the frame slides along (vx, vy) without turning
            return ((x - x0) * math.cos(th0) + (y - y0) * math.sin(th0)) / v.vx
        # The frame turns about a fixed centre c; its heading at a is th0 + a * omega and
        # (p - pos(a)) . heading(a) = 0 reduces to |u| cos(alpha - phi) = vy / omega.
        cx = x0 + (math.cos(th0) * -v.vy - math.sin(th0) * v.vx) / v.omega
        cy = y0 + (math.sin(th0) * -v.vy + math.cos(th0) * v.vx) / v.omega
        ux, uy = x - cx, y - cy
        r = math.hypot(ux, uy)
        k = v.vy / v.omega
        alpha = math.atan2(uy, ux) - th0
        phi = alpha + math.copysign(math.acos(max(-1.0, min(1.0, k / r))) if r > 0 else math.pi / 2, v.omega)
        phi = v.omega / 2 + se2.wrap_angle(phi - v.omega / 2)  # the branch nearest this piece
        return phi / v.omega


@dataclass(frozen=True)
class LaneSegment:
    """One lane through one tile, in world coordinates (metres)."""

    tile: Tile
    way: str  # go_straight, go_left or go_right
    control_points: tuple[Pose, ...]
    width: float  # metres

    @property
    def id(self) -> str:
        """Unique in the map: tile, way and the heading it enters with (degrees, 0 = east)."""
        entry = round(math.degrees(self.control_points[0].theta)) % 360
        return f"{self.tile.i},{self.tile.j}:{self.way}@{entry}"

    @cached_property
    def arcs(self) -> tuple[Arc, ...]:
        return tuple(Arc(a, b) for a, b in zip(self.control_points, self.control_points[1:]))

    @cached_property
    def length(self) -> float:
        return sum(arc.length for arc in self.arcs)

    @property
    def start(self) -> Pose:
        return self.control_points[0]

    @property
    def end(self) -> Pose:
        return self.control_points[-1]

    def pose_at(self, along: float) -> Pose:
        """The centre-line frame ``along`` metres from the lane's start (clamped to the lane)."""
        for arc in self.arcs:
            if along <= arc.length:
                return arc.pose_at(max(0.0, along) / arc.length)
            along -= arc.length
        return self.end


def tile_lanes(tile: Tile, tile_size: float) -> tuple[LaneSegment, ...]:
    """The lanes of one tile: its kind's templates rotated by its orientation, in metres."""
    cx, cy = (tile.i + 0.5) * tile_size, (tile.j + 0.5) * tile_size
    lanes = []
    for way, rotation in TILE_LANES.get(tile.kind, ()):
        turn = tile.angle + math.radians(rotation)
        c, s = math.cos(turn), math.sin(turn)
        points = tuple(Pose(cx + tile_size * (c * px - s * py), cy + tile_size * (s * px + c * py),
                            se2.wrap_angle(turn + th))
                       for px, py, th in LANE_TEMPLATES[way])
        lanes.append(LaneSegment(tile, way, points, LANE_WIDTH * tile_size))
    return tuple(lanes)


class LaneGraph:
    """All lanes of a map, by tile, with which lane continues which."""

    def __init__(self, m: DuckietownMap):
        self.tile_size = m.tile_size
        self.by_tile: dict[tuple[int, int], tuple[LaneSegment, ...]] = {
            (t.i, t.j): tile_lanes(t, m.tile_size) for t in m.tiles() if t.drivable}
        self.segments: tuple[LaneSegment, ...] = tuple(s for lanes in self.by_tile.values() for s in lanes)
        starts: dict[tuple, list[LaneSegment]] = {}
        for s in self.segments:
            starts.setdefault(self._key(s.start), []).append(s)
        self.successors: dict[str, tuple[LaneSegment, ...]] = {
            s.id: tuple(starts.get(self._key(s.end), ())) for s in self.segments}

    def _key(self, p: Pose) -> tuple:
        # Control poses of neighbouring tiles meet exactly up to rounding; 1e-6 tile is plenty.
        q = 1e-6 * self.tile_size
        return round(p.x / q), round(p.y / q), round(math.degrees(p.theta)) % 360

    def lanes_on(self, i: int, j: int) -> tuple[LaneSegment, ...]:
        return self.by_tile.get((i, j), ())

    def follows(self, before: LaneSegment, after: LaneSegment) -> bool:
        """Whether ``after`` starts where ``before`` ends (driving on from one to the other)."""
        return any(s.id == after.id for s in self.successors.get(before.id, ()))
