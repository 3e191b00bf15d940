"""duckietown_map: gd1 parsing, the lane graph and lane poses, against hand-computed values.

Numbers below are worked out from the reference geometry
(../shared/reference/duckietown-maps-and-metrics.md) on the bundled loop map: tile size 0.585 m,
5 rows, so file row r is tile row j = 4 - r; the right lane runs 0.22 tile = 0.1287 m right of a
tile's centre line and is 0.376 tile = 0.21996 m wide.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from duckietown_map import LANE_CENTER_OFFSET, MapError, lane_pose, lane_poses, load_map, parse_map, project
from duckietown_map.se2 import Pose, compose

ROOT = Path(__file__).resolve().parents[2]
MAPS = ROOT / "robot_agent" / "maps"
TS = 0.585
HALF_WIDTH = 0.376 * TS / 2
# An SE(2) geodesic that turns by theta over a chord c is a circular arc of length
# c * (theta / 2) / sin(theta / 2). go_left: two pieces, chords |(0.5, 0.22)| tile, 45 degrees
# each; go_right: chords |(0.2, 0.08)| tile.
ARC = (math.pi / 8) / math.sin(math.pi / 8)
GO_LEFT = 2 * math.hypot(0.5, 0.22) * ARC * TS
GO_RIGHT = 2 * math.hypot(0.2, 0.08) * ARC * TS
EAST_LANE_Y = 1.5 * TS - 0.22 * TS  # bottom road row (j = 1), eastbound lane: 0.7488 m


@pytest.fixture(scope="module")
def loop():
    return load_map(MAPS / "loop.yaml")


@pytest.fixture(scope="module")
def town():
    return load_map(MAPS / "intersections.yaml")


def test_loop_map_tiles_and_start(loop):
    assert (loop.n_rows, loop.n_cols, loop.tile_size) == (5, 6, TS)
    assert loop.tile(2, 1).label == "straight/E"  # file row 3, column 2
    assert loop.tile(1, 3).label == "curve_left/W"  # file row 1, column 1: the top-left corner
    assert loop.tile(2, 2).label == "grass" and not loop.tile(2, 2).drivable
    assert loop.tile_at(1.2, 0.7) is loop.tile(2, 1) and loop.tile_at(-0.1, 0.7) is None
    # starts[0]: tile [2, 3] heading east -> the tile's centre (2.5 ts, 1.5 ts), 0.22 ts to the right.
    assert loop.start == pytest.approx((2.5 * TS, EAST_LANE_Y, 0.0))
    # starts[1]: tile [3, 1] (j = 3) heading west -> 0.22 ts north of the centre (3.5 ts, 3.5 ts).
    assert loop.starts[1] == pytest.approx((3.5 * TS, 3.5 * TS + 0.22 * TS, math.pi))
    assert LANE_CENTER_OFFSET == 0.22


def test_straight_tile_has_two_lanes_one_each_way(loop):
    east, west = sorted(loop.lanes.lanes_on(2, 1), key=lambda s: s.start.theta)
    assert east.start == pytest.approx((2 * TS, EAST_LANE_Y, 0.0))
    assert east.end == pytest.approx((3 * TS, EAST_LANE_Y, 0.0))
    assert west.start == pytest.approx((3 * TS, 1.5 * TS + 0.22 * TS, math.pi))
    assert east.length == pytest.approx(TS) and west.length == pytest.approx(TS)
    assert east.width == pytest.approx(2 * HALF_WIDTH)


def test_curve_lanes_follow_the_orientation_and_have_the_arc_length(loop):
    # Bottom-left corner curve_left/S (tile (1, 1)) joins north and east; its outer lane
    # (go_left) comes down the west side heading south and leaves east into the bottom row.
    lanes = {s.way: s for s in loop.lanes.lanes_on(1, 1)}
    outer, inner = lanes["go_left"], lanes["go_right"]
    assert outer.start == pytest.approx((TS + 0.28 * TS, 2 * TS, -math.pi / 2))
    assert outer.end == pytest.approx((2 * TS, EAST_LANE_Y, 0.0))
    assert outer.length == pytest.approx(GO_LEFT, rel=1e-12)
    assert inner.length == pytest.approx(GO_RIGHT, rel=1e-12)
    assert inner.start == pytest.approx((2 * TS, 1.5 * TS + 0.22 * TS, math.pi))


def test_lane_graph_of_the_loop_is_one_ring_each_way(loop):
    # Counter-clockwise in the right lane is the outer ring: 6 straights and 4 go_left curves.
    seg = next(s for s in loop.lanes.lanes_on(2, 1) if s.start.theta == 0)
    ring, total = [], 0.0
    while seg.id not in ring:
        ring.append(seg.id)
        total += seg.length
        (seg,) = loop.lanes.successors[seg.id]
    assert len(ring) == 10 and seg.id == ring[0]
    assert total == pytest.approx(6 * TS + 4 * GO_LEFT, rel=1e-12)
    assert len(loop.lanes.segments) == 20


def test_intersection_tiles_carry_every_turn(town):
    counts = {t.kind: len(town.lanes.lanes_on(t.i, t.j)) for t in town.tiles() if t.drivable}
    assert counts == {"4way": 12, "3way_left": 6, "straight": 2, "curve_left": 2}
    assert all(town.lanes.successors[s.id] for s in town.lanes.segments)  # no dead end
    # Entering the 4way (tile (3, 3)) from the west in the right lane: right, left and straight
    # all start here, so the lane pose is valid in all three, with lateral 0.
    x, y = 3 * TS + 0.001, 3.5 * TS - 0.22 * TS
    valid = [lp for lp in lane_poses(town, x, y, 0.0) if lp.valid]
    assert sorted(lp.segment.way for lp in valid) == ["go_left", "go_right", "go_straight"]
    assert all(abs(lp.lateral) < 1e-3 and abs(lp.along_lane - 0.001) < 1e-4 for lp in valid)


def test_lane_pose_on_a_straight(loop):
    lp = lane_pose(loop, 1.3, EAST_LANE_Y + 0.05, 0.1)
    assert lp.tile == (2, 1) and lp.segment.start.theta == 0
    assert lp.lateral == pytest.approx(0.05) and lp.relative_heading == pytest.approx(0.1)
    assert lp.along_lane == pytest.approx(1.3 - 2 * TS)
    assert lp.inside and lp.correct_direction and lp.valid
    right = lane_pose(loop, 1.3, EAST_LANE_Y - 0.05, -0.2)
    assert right.lateral == pytest.approx(-0.05) and right.relative_heading == pytest.approx(-0.2)


def test_lane_pose_outside_the_lane_and_facing_the_wrong_way(loop):
    # 12 cm right of the centre line: beyond the half width 0.11 m.
    lp = lane_pose(loop, 1.3, EAST_LANE_Y - 0.12, 0.0)
    assert lp.lateral == pytest.approx(-0.12) and not lp.inside and not lp.valid
    # In the eastbound lane facing west: inside the lane, wrong direction. For the westbound
    # lane the point is 0.44 ts = 0.2574 m to its left (its left is south): outside it.
    backwards = [lp for lp in lane_poses(loop, 1.3, EAST_LANE_Y, math.pi)]
    east = next(lp for lp in backwards if lp.segment.start.theta == 0)
    west = next(lp for lp in backwards if lp.segment.start.theta != 0)
    assert east.inside and not east.correct_direction and abs(east.relative_heading) == pytest.approx(math.pi)
    assert west.lateral == pytest.approx(0.44 * TS) and not west.inside and west.correct_direction
    assert not any(lp.valid for lp in backwards)
    # Exactly 90 degrees off still counts as the right direction (|heading| <= 90 degrees).
    assert lane_pose(loop, 1.3, EAST_LANE_Y, math.pi / 2).correct_direction


def test_lane_pose_off_the_road_is_none(loop):
    assert lane_pose(loop, 2.5 * TS, 2.5 * TS, 0.0) is None  # grass in the middle of the loop
    assert lane_pose(loop, -1.0, 0.5, 0.0) is None  # off the map
    assert lane_poses(loop, 0.3, 0.3, 0.0) == []  # floor


def test_lane_pose_on_a_curve_at_its_middle_control_point(loop):
    # go_left's middle control pose (0, 0, 45 deg) in tile (1, 1), turned by 270 degrees: the
    # tile centre, heading -45 degrees; it is half-way along the lane.
    cx = cy = 1.5 * TS
    lp = lane_pose(loop, cx, cy, -math.pi / 4)
    assert lp.segment.way == "go_left"
    assert lp.lateral == pytest.approx(0.0, abs=1e-12) and lp.relative_heading == pytest.approx(0.0, abs=1e-12)
    assert lp.along_lane == pytest.approx(GO_LEFT / 2)
    # 3 cm to the left of that frame (its left is +45 degrees), heading 0.2 rad more.
    d = 0.03 / math.sqrt(2)
    lp = lane_pose(loop, cx + d, cy + d, -math.pi / 4 + 0.2)
    assert lp.lateral == pytest.approx(0.03) and lp.relative_heading == pytest.approx(0.2)
    assert lp.along_lane == pytest.approx(GO_LEFT / 2)


@pytest.mark.parametrize("way", ["go_left", "go_right"])
@pytest.mark.parametrize("fraction", [0.05, 0.3, 0.5, 0.77, 0.99])
def test_projection_inverts_placing_a_pose_beside_the_centre_line(loop, way, fraction):
    seg = next(s for s in loop.lanes.lanes_on(4, 3) if s.way == way)  # top-right curve
    along = fraction * seg.length
    c = seg.pose_at(along)
    for lateral in (-0.08, 0.0, 0.06):
        x, y = c.x - lateral * math.sin(c.theta), c.y + lateral * math.cos(c.theta)
        lp = project(seg, x, y, c.theta + 0.1)
        assert lp.along_lane == pytest.approx(along, abs=1e-9)
        assert lp.lateral == pytest.approx(lateral, abs=1e-9)
        assert lp.relative_heading == pytest.approx(0.1, abs=1e-9)


@pytest.mark.parametrize("name", ["loop", "intersections"])
def test_the_start_of_every_lane_is_in_that_lane(name):
    # A lane starts on a tile edge where the previous one ends: rounding (a heading of -2e-16
    # instead of 0) must not leave a gap between them, at the centre line or beside it.
    m = load_map(MAPS / f"{name}.yaml")
    for seg in m.lanes.segments:
        for lateral in (-0.05, 0.0, 0.05):
            p = compose(seg.start, Pose(0.0, lateral, 0.0))
            poses = lane_poses(m, p.x, p.y, seg.start.theta)
            mine = [lp for lp in poses if lp.segment.id == seg.id]
            assert len(mine) == 1 and mine[0].valid, (seg.id, lateral)
            assert mine[0].along_lane == pytest.approx(0.0, abs=1e-12)
            assert mine[0].lateral == pytest.approx(lateral, abs=1e-12)
            # ... and the lanes ending there have just been left (0 <= along < length).
            ending = [lp for lp in poses if m.lanes.follows(lp.segment, seg)]
            assert ending and all(lp.along_lane == lp.segment.length and not lp.inside for lp in ending)


def test_before_and_after_a_lane_are_not_inside(loop):
    east = next(s for s in loop.lanes.lanes_on(2, 1) if s.start.theta == 0)
    before = project(east, 2 * TS - 0.1, EAST_LANE_Y, 0.0)
    after = project(east, 3 * TS + 0.1, EAST_LANE_Y + 0.02, 0.0)
    assert before.along_lane == pytest.approx(-0.1) and not before.along_inside
    assert after.along_lane == pytest.approx(TS + 0.1) and after.lateral == pytest.approx(0.02)
    assert not after.along_inside


@pytest.mark.parametrize("data,problem", [
    ({}, "tiles"), ({"tiles": [["straight/E"], ["straight/E", "floor"]]}, "row 1"),
    ({"tiles": [["spaceship/E"]]}, "unknown kind"), ({"tiles": [["straight/Q"]]}, "orientation"),
    ({"tiles": [["floor/E"]]}, "unknown kind"), ({"tiles": [[3]]}, "must be a string"),
    ({"tiles": [["floor"]], "tile_size": -1}, "tile_size"),
    ({"tiles": [["floor", "straight/E"]], "starts": [{"tile": [0, 0], "heading_deg": 0}]},
     r"starts\[0\].*not a drivable"),
    ({"tiles": [["straight/E"]], "start": {"tile": [0, 0], "heading_deg": "east"}}, "start must be"),
])
def test_bad_maps_are_clear_errors(data, problem):
    with pytest.raises(MapError, match=problem):
        parse_map(data, "bad")


def test_unreadable_map_file_names_the_file(tmp_path):
    broken = tmp_path / "broken.yaml"
    broken.write_text("tiles: [[straight/E\n")
    with pytest.raises(MapError, match="broken.yaml"):
        load_map(broken)


# -- cross-check with the simulator's own parser (until it uses this library) -------------------

SIM_CHECK = """
import json, sys
from robot_agent.backends.sim.world import load_map
out = {}
for name in ("loop", "intersections"):
    m = load_map(name)
    probes = [(x / 10 * m.tile_size, y / 10 * m.tile_size) for x in range(-3, 10 * m.n_cols + 3)
              for y in range(-3, 10 * m.n_rows + 3)]
    out[name] = {"tile_size": m.tile_size, "tiles": [[f"{t.kind}/{t.orient}" for t in row] for row in m.tiles],
                 "start": list(m.start), "starts": [list(p) for p in m.starts],
                 "drivable": [m.drivable_at(x + 1e-4, y + 1e-4) for x, y in probes]}
json.dump(out, sys.stdout)
"""


@pytest.fixture(scope="module")
def sim_maps():
    # In a child process: the simulator is the agent's code, this library must not depend on it.
    out = subprocess.run([sys.executable, "-c", SIM_CHECK], capture_output=True, text=True, cwd=ROOT,
                         timeout=60, check=True)
    return json.loads(out.stdout)


@pytest.mark.parametrize("name", ["loop", "intersections"])
def test_simulator_parses_the_bundled_maps_the_same(sim_maps, name):
    sim = sim_maps[name]
    m = load_map(MAPS / f"{name}.yaml")
    assert sim["tile_size"] == m.tile_size
    assert sim["tiles"] == [[f"{t.kind}/{t.orientation}" for t in row] for row in m.rows]
    probes = [(x / 10 * m.tile_size, y / 10 * m.tile_size) for x in range(-3, 10 * m.n_cols + 3)
              for y in range(-3, 10 * m.n_rows + 3)]
    ours = [(t := m.tile_at(x + 1e-4, y + 1e-4)) is not None and t.drivable for x, y in probes]
    assert sim["drivable"] == ours


@pytest.mark.parametrize("name", ["loop", "intersections"])
def test_simulator_places_robots_on_the_metrics_lane_centre(sim_maps, name):
    """The sim's start poses are where the metrics say the right lane's centre is."""
    m = load_map(MAPS / f"{name}.yaml")
    starts = sim_maps[name]["starts"] or [sim_maps[name]["start"]]
    ours = m.starts or (m.start,)
    assert len(starts) == len(ours)
    for theirs, mine in zip(starts, ours):
        assert theirs == pytest.approx(list(mine), abs=1e-9)
    for x, y, yaw in starts:
        lp = lane_pose(m, x, y, yaw)
        assert lp.valid and lp.lateral == pytest.approx(0.0, abs=1e-9)
        assert lp.relative_heading == pytest.approx(0.0, abs=1e-9)


def test_pose_type_is_a_plain_tuple():
    assert Pose(1.0, 2.0, 0.5) == (1.0, 2.0, 0.5)


# -- agreement with duckietown-world (the challenges' implementation) ---------------------------

DTWORLD_PYTHON = ROOT / ".venv-dtworld" / "bin" / "python"


@pytest.mark.slow
@pytest.mark.timeout(300)
@pytest.mark.skipif(not DTWORLD_PYTHON.exists(),
                    reason="duckietown-world's Python 3.8 environment is missing: run scripts/setup-dtworld-env.sh")
def test_lane_poses_and_metrics_agree_with_duckietown_world(tmp_path):
    # 70 lane-guided + 20 uniform random poses and one 8 s random drive per map: 180 poses in all.
    report = tmp_path / "agreement.json"
    args = ["--poses", "70", "--uniform", "20", "--drives", "1", "--drive-seconds", "8", "--seed", "7",
            "--json", str(report)]
    out = subprocess.run([sys.executable, str(ROOT / "bench" / "duckietown_world_agreement.py"), *args],
                         capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert out.returncode == 0, out.stdout + out.stderr
    data = json.loads(report.read_text())
    for name in ("loop.yaml", "intersections.yaml"):
        stats = data[name]["lane_poses"]
        assert stats["random_poses"] == 90 and stats["valid_in_both"] >= 40 and stats["valid_sets_differ"] == 0
        assert not any(stats["disagreements"].values())
        assert all(row["agree"] for row in data[name]["metrics"])
