"""Duckietown maps in the gd1 YAML format, and a top-down texture of them for the camera.

Coordinates: tile (i, j) has column i and j = n_rows - 1 - row (row 0 is the top); world x
points east, y north, in metres; the centre of tile (i, j) is ((i + .5) * ts, (j + .5) * ts).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import yaml

MAPS_DIR = Path(__file__).resolve().parents[2] / "maps"
DRIVABLE = {"straight", "curve_left", "curve_right", "3way_left", "3way_right", "4way"}
# Edges a tile's road reaches at orientation E (0 degrees).
_EDGES = {
    "straight": {"W", "E"}, "curve_right": {"W", "S"}, "curve_left": {"W", "N"},
    "3way_left": {"W", "N", "E"}, "3way_right": {"E", "S", "W"}, "4way": {"N", "E", "S", "W"},
}
# As in the published Duckietown maps (loop_empty: curve_left/W is the top-left corner):
# the letter turns the tile counter-clockwise in the order E, N, W, S.
_ORIENT_DEG = {"E": 0, "N": 90, "W": 180, "S": 270}
_CCW = {"E": "N", "N": "W", "W": "S", "S": "E"}
# Centre of the right lane from the tile's centre line, in tile units: the reference lane
# geometry's go-straight runs at -0.22 (shared/reference/duckietown-maps-and-metrics.md), so
# that placement agrees with the lane-following metrics.
LANE_OFFSET = 0.22

PX_PER_M = 200
COLORS = {  # BGR
    "road": (38, 38, 38), "white": (235, 235, 235), "yellow": (40, 200, 235), "red": (40, 40, 200),
    "floor": (150, 160, 165), "grass": (60, 140, 70), "asphalt": (70, 70, 70), "empty": (20, 20, 20),
}


class MapError(ValueError):
    pass


@dataclass(frozen=True)
class Tile:
    kind: str
    orient: str  # N/E/S/W; E for bare kinds

    @property
    def drivable(self) -> bool:
        return self.kind in DRIVABLE

    @property
    def edges(self) -> set[str]:
        edges = set(_EDGES.get(self.kind, set()))
        for _ in range(_ORIENT_DEG[self.orient] // 90):
            edges = {_CCW[e] for e in edges}
        return edges


@dataclass
class DuckietownMap:
    name: str
    tile_size: float
    tiles: list[list[Tile]]  # [row][col], row 0 at the top
    start: tuple[float, float, float]  # x, y, yaw
    starts: list[tuple[float, float, float]] = field(default_factory=list)  # declared start poses, in order

    @property
    def n_rows(self) -> int:
        return len(self.tiles)

    @property
    def n_cols(self) -> int:
        return len(self.tiles[0])

    @property
    def size_m(self) -> tuple[float, float]:
        return self.n_cols * self.tile_size, self.n_rows * self.tile_size

    def tile_at(self, x: float, y: float) -> Tile | None:
        i, j = int(math.floor(x / self.tile_size)), int(math.floor(y / self.tile_size))
        if not (0 <= i < self.n_cols and 0 <= j < self.n_rows):
            return None
        return self.tiles[self.n_rows - 1 - j][i]

    def drivable_at(self, x: float, y: float) -> bool:
        tile = self.tile_at(x, y)
        return tile is not None and tile.drivable

    def start_poses(self, n: int) -> list[tuple[float, float, float]]:
        """``n`` start poses for a lab: the map's declared starts, then the right lane of each
        further straight tile (heading along its road), in reading order."""
        poses = list(self.starts or [self.start])
        for r, row in enumerate(self.tiles):
            for c, t in enumerate(row):
                if len(poses) >= n:
                    return poses[:n]
                if t.kind == "straight":
                    heading = 0.0 if t.edges == {"W", "E"} else math.pi / 2
                    pose = _lane_pose(self, c, r, heading)
                    if all(math.hypot(pose[0] - p[0], pose[1] - p[1]) > self.tile_size / 2 for p in poses):
                        poses.append(pose)
        if len(poses) < n:
            raise MapError(f"{self.name}: room for {len(poses)} robots (one per straight tile), not {n}")
        return poses[:n]

    def describe(self) -> dict:
        return {"name": self.name, "tile_size": self.tile_size, "rows": self.n_rows, "cols": self.n_cols,
                "tiles": [[f"{t.kind}/{t.orient}" for t in row] for row in self.tiles]}


def load_map(path_or_name: str | Path) -> DuckietownMap:
    path = Path(path_or_name)
    if not path.suffix:
        path = MAPS_DIR / f"{path_or_name}.yaml"
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError, UnicodeDecodeError) as exc:
        raise MapError(f"{path}: cannot read map: {exc}") from exc
    return parse_map(data, path.stem)


def parse_map(data, name: str = "map") -> DuckietownMap:
    if not isinstance(data, dict) or not isinstance(data.get("tiles"), list) or not data["tiles"]:
        raise MapError(f"{name}: a map needs a non-empty 'tiles' list of rows")
    tile_size = data.get("tile_size", 0.585)
    if not isinstance(tile_size, (int, float)) or not 0.1 <= tile_size <= 5:
        raise MapError(f"{name}: tile_size must be a number of metres between 0.1 and 5")
    rows = []
    for r, row in enumerate(data["tiles"]):
        if not isinstance(row, list) or len(row) != len(data["tiles"][0]) or not row:
            raise MapError(f"{name}: row {r} must be a list as long as the first row")
        parsed = []
        for c, cell in enumerate(row):
            if not isinstance(cell, str):
                raise MapError(f"{name}: tile ({r}, {c}) must be a string like 'straight/E'")
            kind, _, orient = cell.partition("/")
            orient = orient or "E"
            if orient not in _ORIENT_DEG:
                raise MapError(f"{name}: tile ({r}, {c}) {cell!r}: orientation must be N, E, S or W")
            if kind not in DRIVABLE and kind not in COLORS:
                raise MapError(f"{name}: tile ({r}, {c}) {cell!r}: unknown kind {kind!r}")
            parsed.append(Tile(kind, orient))
        rows.append(parsed)
    m = DuckietownMap(name, float(tile_size), rows, (0.0, 0.0, 0.0))
    starts = data.get("starts", [])
    if not isinstance(starts, list):
        raise MapError(f"{name}: starts must be a list of {{tile: [column, row], heading_deg}}")
    m.starts = [_start_pose(m, s, f"starts[{k}]") for k, s in enumerate(starts)]
    if "start" in data:
        m.start = _start_pose(m, data["start"], "start")
    elif m.starts:
        m.start = m.starts[0]
    else:  # the first drivable tile, heading east
        row, col = next(((r, c) for r, rw in enumerate(m.tiles) for c, t in enumerate(rw) if t.drivable), (0, 0))
        m.start = _lane_pose(m, col, row, 0.0)
    return m


def _start_pose(m: DuckietownMap, start, where: str) -> tuple[float, float, float]:
    tile = start.get("tile") if isinstance(start, dict) else None
    heading = start.get("heading_deg", 0) if isinstance(start, dict) else None
    if not (isinstance(tile, list) and len(tile) == 2 and all(isinstance(v, int) for v in tile)
            and isinstance(heading, (int, float)) and not isinstance(heading, bool)):
        raise MapError(f"{m.name}: {where} must be {{tile: [column, row], heading_deg: number}}")
    col, row = tile
    if not (0 <= col < m.n_cols and 0 <= row < m.n_rows and m.tiles[row][col].drivable):
        raise MapError(f"{m.name}: {where}: tile [{col}, {row}] is not a drivable tile of the map")
    return _lane_pose(m, col, row, math.radians(heading))


def _lane_pose(m: DuckietownMap, col: int, row: int, heading: float) -> tuple[float, float, float]:
    """The centre of the right lane of tile [col, row] for a robot heading ``heading``."""
    j = m.n_rows - 1 - row
    cx, cy = (col + 0.5) * m.tile_size, (j + 0.5) * m.tile_size
    off = LANE_OFFSET * m.tile_size  # right-hand lane: to the right of the heading
    return cx + off * math.sin(heading), cy - off * math.cos(heading), math.atan2(math.sin(heading), math.cos(heading))


# -- texture ------------------------------------------------------------------------------------

def _tile_image(tile: Tile, px: int) -> np.ndarray:
    if not tile.drivable:
        return np.full((px, px, 3), COLORS.get(tile.kind, COLORS["floor"]), np.uint8)
    img = np.full((px, px, 3), COLORS["road"], np.uint8)
    edges = tile.edges
    w = max(2, int(0.048 / 0.585 * px))  # 48 mm tape on a 585 mm tile
    yw = max(1, w // 2)
    # image coordinates: x right (east), y down (south)
    side = {"N": ((0, 0), (px, w)), "S": ((0, px - w), (px, px)), "W": ((0, 0), (w, px)), "E": ((px - w, 0), (px, px))}
    corner = {("N", "W"): (0, 0), ("N", "E"): (px, 0), ("S", "W"): (0, px), ("S", "E"): (px, px)}
    if len(edges) == 2 and edges in ({"W", "E"}, {"N", "S"}):
        for e in {"N", "S", "E", "W"} - edges:
            cv2.rectangle(img, *side[e], COLORS["white"], -1)
        horizontal = edges == {"W", "E"}
        for k in range(0, px, px // 4):
            a, b = k + px // 16, k + px // 8 + px // 16
            if horizontal:
                cv2.rectangle(img, (a, px // 2 - yw // 2), (b, px // 2 + yw // 2), COLORS["yellow"], -1)
            else:
                cv2.rectangle(img, (px // 2 - yw // 2, a), (px // 2 + yw // 2, b), COLORS["yellow"], -1)
    elif len(edges) == 2:  # a curve around the corner between its two edges
        key = tuple(sorted(edges, key="NSWE".index))
        c = corner[key]
        start = {(0, 0): 0, (px, 0): 90, (px, px): 180, (0, px): 270}[c]
        cv2.ellipse(img, c, (px - w // 2, px - w // 2), 0, start, start + 90, COLORS["white"], w)
        cv2.ellipse(img, c, (w, w), 0, start, start + 90, COLORS["white"], w)
        for a in range(0, 90, 18):
            cv2.ellipse(img, c, (px // 2, px // 2), 0, start + a + 3, start + a + 12, COLORS["yellow"], yw)
    else:  # intersection: walls where no road leaves, stop lines where roads enter
        for e in {"N", "S", "E", "W"} - edges:
            cv2.rectangle(img, *side[e], COLORS["white"], -1)
        for (e1, e2), c in corner.items():
            if e1 in edges and e2 in edges:
                start = {(0, 0): 0, (px, 0): 90, (px, px): 180, (0, px): 270}[c]
                cv2.ellipse(img, c, (w, w), 0, start, start + 90, COLORS["white"], w)
        stop = {"W": ((0, px // 2), (w, px)), "E": ((px - w, 0), (px, px // 2)),
                "N": ((0, 0), (px // 2, w)), "S": ((px // 2, px - w), (px, px))}
        for e in edges:
            cv2.rectangle(img, *stop[e], COLORS["red"], -1)
    return img


def render_texture(m: DuckietownMap, px_per_m: int = PX_PER_M) -> np.ndarray:
    """The map seen from above, BGR; pixel (0, 0) is the north-west corner of the map."""
    px = int(round(m.tile_size * px_per_m))
    rows = [np.hstack([_tile_image(t, px) for t in row]) for row in m.tiles]
    return np.ascontiguousarray(np.vstack(rows))
