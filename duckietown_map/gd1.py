"""Duckietown maps in the "gd1" YAML format.

Coordinates: tile (i, j) has column i and j = n_rows - 1 - row (row 0 is the top of the file);
world x points east, y north, in metres; tile (i, j) spans [i, i + 1) x [j, j + 1) tile sizes
and its centre is ((i + .5) * ts, (j + .5) * ts). An orientation letter turns the tile's
template counter-clockwise: E = 0, N = 90, W = 180, S = 270 degrees.

``start`` / ``starts`` are this project's keys (not gd1's): a tile [column, row] and a heading
in degrees; the pose is the centre of the right lane there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING

import yaml

from .se2 import Pose, wrap_angle

if TYPE_CHECKING:
    from .lanes import LaneGraph

DRIVABLE_KINDS = frozenset({"straight", "curve_left", "curve_right", "3way_left", "3way_right", "4way"})
GROUND_KINDS = frozenset({"floor", "asphalt", "grass", "empty"})
ORIENTATION_DEG = {"E": 0, "N": 90, "W": 180, "S": 270}
DEFAULT_TILE_SIZE = 0.585
# The right lane's centre line runs this far (tile units) right of the tile's centre line, and
# the lane is this wide: the reference geometry (22 cm lanes on 58.5 cm tiles).
LANE_CENTER_OFFSET = 0.22
LANE_WIDTH = 0.376


class MapError(ValueError):
    """A map file or document that is not a usable gd1 map; the message names what and where."""


@dataclass(frozen=True)
class Tile:
    i: int  # column
    j: int  # row counted from the bottom
    kind: str
    orientation: str  # N/E/S/W; E for a bare kind

    @property
    def drivable(self) -> bool:
        return self.kind in DRIVABLE_KINDS

    @property
    def angle(self) -> float:
        """The template's rotation, radians counter-clockwise."""
        return math.radians(ORIENTATION_DEG[self.orientation])

    @property
    def label(self) -> str:
        return f"{self.kind}/{self.orientation}" if self.drivable else self.kind


@dataclass(eq=False)
class DuckietownMap:
    name: str
    tile_size: float
    rows: tuple[tuple[Tile, ...], ...]  # as in the file: rows[0] is the top row
    starts: tuple[Pose, ...] = ()
    objects: list | dict = field(default_factory=list)  # as in the file; not interpreted here

    @property
    def n_rows(self) -> int:
        return len(self.rows)

    @property
    def n_cols(self) -> int:
        return len(self.rows[0])

    @property
    def size(self) -> tuple[float, float]:
        """Width and height in metres."""
        return self.n_cols * self.tile_size, self.n_rows * self.tile_size

    @property
    def start(self) -> Pose:
        """The first declared start, else the right lane of the first drivable tile heading east."""
        if self.starts:
            return self.starts[0]
        first = next((t for t in self.tiles() if t.drivable), None)
        if first is None:
            raise MapError(f"{self.name}: the map has no drivable tile to start on")
        return right_lane_pose(self, first.i, first.j, 0.0)

    def tiles(self):
        """Every tile, in reading order (top row first)."""
        for row in self.rows:
            yield from row

    def tile(self, i: int, j: int) -> Tile | None:
        if not (0 <= i < self.n_cols and 0 <= j < self.n_rows):
            return None
        return self.rows[self.n_rows - 1 - j][i]

    def tile_at(self, x: float, y: float) -> Tile | None:
        """The tile under world point (x, y), or None off the map."""
        return self.tile(math.floor(x / self.tile_size), math.floor(y / self.tile_size))

    def tile_center(self, i: int, j: int) -> tuple[float, float]:
        return (i + 0.5) * self.tile_size, (j + 0.5) * self.tile_size

    @cached_property
    def lanes(self) -> LaneGraph:
        from .lanes import LaneGraph

        return LaneGraph(self)


def right_lane_pose(m: DuckietownMap, i: int, j: int, heading: float) -> Pose:
    """The pose at the tile's centre moved right of ``heading`` onto the right lane's centre line."""
    cx, cy = m.tile_center(i, j)
    off = LANE_CENTER_OFFSET * m.tile_size
    return Pose(cx + off * math.sin(heading), cy - off * math.cos(heading), wrap_angle(heading))


def load_map(path: str | Path) -> DuckietownMap:
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError, UnicodeDecodeError) as exc:
        raise MapError(f"{path}: cannot read map: {exc}") from exc
    return parse_map(data, path.stem)


def parse_map(data, name: str = "map") -> DuckietownMap:
    """A map from a parsed gd1 YAML document; ``name`` is used in error messages."""
    if not isinstance(data, dict):
        raise MapError(f"{name}: a map is a mapping with a 'tiles' key")
    tiles = data.get("tiles")
    if not isinstance(tiles, list) or not tiles or not isinstance(tiles[0], list) or not tiles[0]:
        raise MapError(f"{name}: 'tiles' must be a non-empty list of non-empty rows")
    tile_size = data.get("tile_size", DEFAULT_TILE_SIZE)
    if isinstance(tile_size, bool) or not isinstance(tile_size, (int, float)) or not 0.05 <= tile_size <= 10:
        raise MapError(f"{name}: tile_size must be a number of metres between 0.05 and 10, not {tile_size!r}")
    n_rows, n_cols = len(tiles), len(tiles[0])
    rows = []
    for r, row in enumerate(tiles):
        if not isinstance(row, list) or len(row) != n_cols:
            raise MapError(f"{name}: tiles row {r} must be a list of {n_cols} tiles, like row 0")
        rows.append(tuple(_parse_tile(name, cell, r, c, n_rows) for c, cell in enumerate(row)))
    objects = data.get("objects", [])
    if not isinstance(objects, (list, dict)):
        raise MapError(f"{name}: 'objects' must be a list or a mapping")
    m = DuckietownMap(name, float(tile_size), tuple(rows), (), objects)
    m.starts = tuple(_parse_starts(m, data))
    return m


def _parse_tile(name: str, cell, r: int, c: int, n_rows: int) -> Tile:
    if not isinstance(cell, str):
        raise MapError(f"{name}: tile at row {r}, column {c} must be a string like 'straight/E', not {cell!r}")
    kind, slash, orientation = (part.strip() for part in cell.partition("/"))
    if kind in DRIVABLE_KINDS:
        orientation = orientation or "E"
        if orientation not in ORIENTATION_DEG:
            raise MapError(f"{name}: tile at row {r}, column {c} {cell!r}: orientation must be N, E, S or W")
    elif kind in GROUND_KINDS and not slash:
        orientation = "E"
    else:
        known = ", ".join(sorted(DRIVABLE_KINDS | GROUND_KINDS))
        raise MapError(f"{name}: tile at row {r}, column {c} {cell!r}: unknown kind (known: {known})")
    return Tile(c, n_rows - 1 - r, kind, orientation)


def _parse_starts(m: DuckietownMap, data: dict):
    declared = []
    if "start" in data:
        declared.append(("start", data["start"]))
    starts = data.get("starts", [])
    if not isinstance(starts, list):
        raise MapError(f"{m.name}: 'starts' must be a list of {{tile: [column, row], heading_deg}}")
    declared += [(f"starts[{k}]", s) for k, s in enumerate(starts)]
    for where, start in declared:
        tile = start.get("tile") if isinstance(start, dict) else None
        heading = start.get("heading_deg", 0) if isinstance(start, dict) else None
        if not (isinstance(tile, list) and len(tile) == 2 and all(type(v) is int for v in tile)
                and isinstance(heading, (int, float)) and not isinstance(heading, bool)):
            raise MapError(f"{m.name}: {where} must be {{tile: [column, row], heading_deg: number}}")
        col, row = tile
        if not (0 <= col < m.n_cols and 0 <= row < m.n_rows and m.rows[row][col].drivable):
            raise MapError(f"{m.name}: {where}: tile [{col}, {row}] is not a drivable tile of the map")
        yield right_lane_pose(m, col, m.n_rows - 1 - row, math.radians(heading))
