"""Lane-following metrics, MPD/MOD and ranking on hand-computed trajectories (bundled loop map).

Geometry used below (see test_lane_geometry.py): tile size 0.585 m; the bottom road row is tile
row j = 1 with straights on columns 2 and 3 (x from 1.17 m to 2.34 m); its eastbound lane's
centre is y = 1.5 * 0.585 - 0.22 * 0.585 = 0.7488 m, the westbound one's y = 1.0062 m; the lane
is 0.376 * 0.585 = 0.21996 m wide. Steps are integrated as left Riemann sums.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from duckietown_map import (
    METRIC_KEYS, METRIC_UNITS, DeviationError, PoseLogError, Score, aido_lf_scores, compare, episode_metrics, leaves_road_at, load_map,
    median_scores, metric_series, mpd_mod, rank,
)
from duckietown_map.se2 import Pose, compose

MAPS = Path(__file__).resolve().parents[2] / "robot_agent" / "maps"
TS = 0.585
EAST_Y = 1.5 * TS - 0.22 * TS
WEST_Y = 1.5 * TS + 0.22 * TS
HALF_WIDTH = 0.376 * TS / 2
ARC = (math.pi / 8) / math.sin(math.pi / 8)
GO_LEFT = 2 * math.hypot(0.5, 0.22) * ARC * TS  # outer curve lane length (test_lane_geometry)
# The centre-line frame of a go_left piece points 1.25 degrees off its path: atan2(0.22, 0.5)
# (the chord's direction) minus 22.5 degrees (half the turn); distance "along the lane
# direction" on a curve is the arc length times cos of that.
CRAB = math.atan2(0.22, 0.5) - math.pi / 8
RING = 6 * TS + 4 * GO_LEFT


@pytest.fixture(scope="module")
def loop():
    return load_map(MAPS / "loop.yaml")


def straight_drive(x0, y, yaw, vx, seconds=4.0, rate=10.0, vy=0.0):
    n = int(round(seconds * rate))
    return [(k / rate, x0 + vx * k / rate, y + vy * k / rate, yaw) for k in range(n + 1)]


def ring_drive(m, samples, lateral=lambda s: 0.0, heading=lambda s: 0.0, start_along=0.0, laps=1.0, rate=100.0):
    """Counter-clockwise round the loop's outer ring from the start pose, ``laps`` times, at
    ``samples`` evenly spaced progress values, offset from the centre-line frame by lateral(s)
    (left) and heading(s), s being the progress from the start pose."""
    first = next(s for s in m.lanes.lanes_on(2, 1) if s.start.theta == 0)
    chain, seg = [], first
    while not chain or seg is not first:
        chain.append(seg)
        (seg,) = m.lanes.successors[seg.id]
    origin = TS / 2  # the start pose is half-way along the first lane
    log = []
    for k in range(samples + 1):
        s = start_along + laps * RING * k / samples
        rest, i = (origin + s) % RING, 0
        while rest > chain[i].length and i < len(chain) - 1:
            rest -= chain[i].length
            i += 1
        frame = chain[i].pose_at(rest)
        p = compose(frame, Pose(0.0, lateral(s), heading(s)))
        log.append((k / rate, p.x, p.y, p.theta))
    return log


def test_centred_straight_drive(loop):
    # 0.2 m/s east for 4 s along the lane centre: 0.8 m, all of it along the lane.
    mt = episode_metrics(loop, straight_drive(1.2, EAST_Y, 0.0, 0.2))
    assert mt.survival_time == pytest.approx(4.0)
    assert mt.driven_any == pytest.approx(0.8)
    assert mt.driven_lanedir == pytest.approx(0.8)
    assert mt.driven_lanedir_consec == pytest.approx(0.8)
    assert mt.deviation_center_line == pytest.approx(0.0, abs=1e-12)
    assert mt.deviation_heading == pytest.approx(0.0, abs=1e-12)
    assert mt.in_drivable_lane == 0.0


@pytest.mark.parametrize("offset", [0.05, -0.05])
def test_constant_5cm_offset(loop, offset):
    # |lateral| 0.05 m for 40 steps of 0.1 s: 0.2 m*s, i.e. 0.2 / 0.585 = 0.3419 tile-units*s.
    mt = episode_metrics(loop, straight_drive(1.2, EAST_Y + offset, 0.0, 0.2))
    assert mt.deviation_center_line == pytest.approx(0.2)
    assert mt.deviation_center_line_tiles == pytest.approx(0.2 / 0.585)
    assert mt.driven_lanedir_consec == pytest.approx(0.8)
    assert mt.in_drivable_lane == 0.0
    assert mt.as_dict()["deviation-center-line"] == pytest.approx(0.2)
    assert list(mt.as_dict()) == list(METRIC_KEYS) and set(METRIC_UNITS) == set(METRIC_KEYS)


def test_full_loop(loop):
    # One lap of the outer ring along the lane centre, 2400 samples 0.01 s apart (24 s).
    log = ring_drive(loop, 2400)
    assert log[0][1:3] == pytest.approx(loop.start[:2]) and log[-1][1:3] == pytest.approx(loop.start[:2])
    mt = episode_metrics(loop, log)
    assert mt.survival_time == pytest.approx(24.0)
    assert mt.driven_any == pytest.approx(RING, abs=1e-4)  # chords of 2.6 mm: short by ~1e-5 m
    assert mt.driven_lanedir == pytest.approx(6 * TS + 4 * GO_LEFT * math.cos(CRAB), abs=5e-5)
    assert mt.driven_lanedir_consec == pytest.approx(mt.driven_lanedir)  # every tile in its one lane
    assert mt.deviation_center_line == pytest.approx(0.0, abs=1e-9)
    assert mt.deviation_heading == pytest.approx(0.0, abs=1e-9)
    assert mt.in_drivable_lane == 0.0


def test_spinning_in_place_earns_nothing_and_counts_as_out_of_lane(loop):
    # On the lane centre, turning at pi/2 rad/s for 4 s (one turn), sampled at 10 Hz from
    # pi/40: heading at step k is pi/40 + k pi/20. Facing more than 90 degrees off the lane for
    # k = 10..29 (pi/40 + k pi/20 in (pi/2, 3pi/2)): 20 steps = 2.0 s out of the lane.
    x, y = loop.start[:2]
    log = [(k / 10, x, y, math.pi / 40 + k * math.pi / 20) for k in range(41)]
    mt = episode_metrics(loop, log)
    assert mt.driven_any == 0.0 and mt.driven_lanedir == 0.0 and mt.driven_lanedir_consec == 0.0
    assert mt.in_drivable_lane == pytest.approx(2.0)
    assert mt.survival_time == pytest.approx(4.0)
    # |heading| summed over the in-lane steps k = 0..9 and 30..39: (pi/40)(1 + 3 + ... + 19) twice
    # = 5 pi, times 0.1 s.
    assert mt.deviation_heading == pytest.approx(0.5 * math.pi)
    assert mt.deviation_center_line == pytest.approx(0.0, abs=1e-12)


def test_driving_backwards_is_negative(loop):
    # Facing east (the lane's way) but moving west at 0.2 m/s for 4 s.
    mt = episode_metrics(loop, straight_drive(2.0, EAST_Y, 0.0, -0.2))
    assert mt.driven_any == pytest.approx(0.8)
    assert mt.driven_lanedir == pytest.approx(-0.8)
    assert mt.driven_lanedir_consec == pytest.approx(-0.8)
    assert mt.in_drivable_lane == 0.0


def test_wrong_lane(loop):
    # Eastbound in the westbound lane: 0.2574 m left of the eastbound lane (outside it) and
    # facing against the westbound one: never in a drivable lane.
    mt = episode_metrics(loop, straight_drive(1.2, WEST_Y, 0.0, 0.2))
    assert mt.driven_any == pytest.approx(0.8)
    assert mt.driven_lanedir == 0.0 and mt.driven_lanedir_consec == 0.0
    assert mt.in_drivable_lane == pytest.approx(4.0)
    assert mt.deviation_center_line == 0.0 and mt.deviation_heading == 0.0


def test_turning_round_on_a_tile_counts_only_the_first_lane(loop):
    # East 0.2 m in the eastbound lane, then (one step) into the westbound lane facing west and
    # back 0.2 m: both legs are along a lane (driven_lanedir 0.4), but on tile (2, 1) only the
    # lane first used counts for driven_lanedir_consec (0.2).
    east = [(k / 10, 1.2 + 0.02 * k, EAST_Y, 0.0) for k in range(11)]
    west = [(1.1 + k / 10, 1.4 - 0.02 * k, WEST_Y, math.pi) for k in range(11)]
    mt = episode_metrics(loop, east + west)
    assert mt.driven_lanedir == pytest.approx(0.4)
    assert mt.driven_lanedir_consec == pytest.approx(0.2)


def test_leaving_the_road(loop):
    # From the lane centre at x = 1.3, heading -60 degrees at 0.2 m/s for 2 s, 10 Hz: after k
    # steps 0.02 k m driven, lateral -0.02 k sin 60 = -0.0173 k m, still inside (|lateral| <=
    # 0.10998 m) for k <= 6; off the road tile (y < 0.585 m) from k = 10.
    c, s = math.cos(-math.pi / 3), math.sin(-math.pi / 3)
    log = [(k / 10, 1.3 + 0.02 * k * c, EAST_Y + 0.02 * k * s, -math.pi / 3) for k in range(21)]
    mt = episode_metrics(loop, log)
    assert mt.survival_time == pytest.approx(2.0)
    assert mt.driven_any == pytest.approx(0.4)
    assert mt.driven_lanedir == pytest.approx(7 * 0.02 * 0.5)  # 7 in-lane steps of 0.01 m ahead
    assert mt.in_drivable_lane == pytest.approx(1.3)  # steps 7..19
    assert mt.deviation_center_line == pytest.approx(0.1 * 0.02 * math.sin(math.pi / 3) * sum(range(7)))
    assert mt.deviation_heading == pytest.approx(7 * (math.pi / 3) * 0.1)
    assert leaves_road_at(loop, log) == pytest.approx(1.0)
    assert leaves_road_at(loop, straight_drive(1.2, EAST_Y, 0.0, 0.2)) is None


def test_metric_series_accumulates_to_the_totals(loop):
    log = straight_drive(1.2, EAST_Y + 0.05, 0.0, 0.2)
    series = metric_series(loop, log)
    assert list(series.t) == [row[0] for row in log]
    cum = series.cumulative("deviation-center-line")
    assert cum[0] == 0.0 and cum[20] == pytest.approx(0.1) and cum[-1] == pytest.approx(0.2)
    assert series.totals() == episode_metrics(loop, log)


@pytest.mark.parametrize("log,problem", [
    ([], "shape"), ([(0, 1, 2)], "shape"), ([(0, 1, 2, "x")], "4 numbers"),
    ([(0, 1, 2, 0), (1, float("nan"), 2, 0)], "row 1"), ([(0, 1, 2, 0), (0, 1, 2, 0)], "row 1: time 0.0 is not after"),
])
def test_bad_pose_logs_are_clear_errors(loop, log, problem):
    with pytest.raises(PoseLogError, match=problem):
        episode_metrics(loop, log)


# -- MPD / MOD ----------------------------------------------------------------------------------

def weave(s):
    return 0.02 * math.sin(2 * math.pi * s / 1.5)


def sway(s):
    return 0.1 * math.cos(2 * math.pi * s / 1.1)


def test_mpd_mod_of_a_trajectory_against_itself_is_zero(loop):
    log = ring_drive(loop, 1200, weave, sway)
    d = mpd_mod(loop, log, reference=log)
    assert d.mpd == pytest.approx(0.0, abs=1e-12) and d.mod == pytest.approx(0.0, abs=1e-10)
    assert d.mpd_std == pytest.approx(0.0, abs=1e-12)
    assert d.length == pytest.approx(RING, abs=0.01)


def test_mpd_of_a_laterally_shifted_copy_is_the_shift(loop):
    reference = ring_drive(loop, 1200, weave, sway)
    shifted = ring_drive(loop, 1200, lambda s: weave(s) + 0.03, sway)
    d = mpd_mod(loop, shifted, reference=reference)
    assert d.mpd == pytest.approx(0.03, abs=1e-9) and d.mpd_std == pytest.approx(0.0, abs=1e-9)
    assert d.mod == pytest.approx(0.0, abs=1e-7)
    assert mpd_mod(loop, reference, reference=shifted).mpd == pytest.approx(-0.03, abs=1e-9)


def test_mod_of_a_turned_copy_is_the_angle(loop):
    reference = ring_drive(loop, 1200, weave, sway)
    turned = ring_drive(loop, 1200, weave, lambda s: sway(s) + math.radians(4))
    d = mpd_mod(loop, turned, reference=reference)
    assert d.mod == pytest.approx(4.0, abs=1e-7) and d.mod_std == pytest.approx(0.0, abs=1e-7)
    assert d.mpd == pytest.approx(0.0, abs=1e-9)


def test_mpd_compares_at_the_same_place_not_the_same_time(loop):
    # The same lateral profile (a function of where on the lane), started 0.1 m further on and
    # sampled at other points: compared over their common stretch, the deviation is zero.
    reference = ring_drive(loop, 1200, weave, sway, laps=0.8)
    later = ring_drive(loop, 1000, weave, sway, start_along=0.1, laps=0.7)
    d = mpd_mod(loop, later, reference=reference)
    assert d.mpd == pytest.approx(0.0, abs=2e-5) and d.mod == pytest.approx(0.0, abs=2e-3)
    assert d.length == pytest.approx(0.7 * RING, abs=0.01)


def test_mpd_against_the_lane_centre(loop):
    # No reference: the lane centre. A constant 5 cm left, 2 degrees left: MPD 0.05 m, MOD 2.
    log = straight_drive(1.2, EAST_Y + 0.05, math.radians(2), 0.2)
    d = mpd_mod(loop, log)
    assert d.mpd == pytest.approx(0.05) and d.mod == pytest.approx(2.0)
    assert d.length == pytest.approx(0.8)


def test_mpd_needs_trajectories_in_a_lane(loop):
    with pytest.raises(DeviationError, match="in-lane samples"):
        mpd_mod(loop, straight_drive(1.2, WEST_Y, 0.0, 0.2))  # the wrong lane throughout
    with pytest.raises(DeviationError, match="step"):
        mpd_mod(loop, straight_drive(1.2, EAST_Y, 0.0, 0.2), step=0)


# -- ranking ------------------------------------------------------------------------------------

LF = aido_lf_scores()


def test_aido_scores_are_in_our_units():
    assert [(s.key, s.higher_is_better, s.tolerance) for s in LF] == [
        ("driven_lanedir_consec", True, 0.62), ("survival_time", True, 2.0),
        ("deviation-center-line", False, pytest.approx(0.00585)), ("in-drivable-lane", False, 0.2)]


def test_values_within_tolerance_tie_and_fall_through_to_the_next_score():
    a = {"driven_lanedir_consec": 5.0, "survival_time": 60.0, "deviation-center-line": 1.0, "in-drivable-lane": 0.0}
    b = {"driven_lanedir_consec": 5.5, "survival_time": 50.0, "deviation-center-line": 1.0, "in-drivable-lane": 0.0}
    assert compare(a, b, LF) == 1 and compare(b, a, LF) == -1  # 0.5 m < 0.62 m: survival decides
    c = dict(a, **{"driven_lanedir_consec": 5.7})  # 0.7 m > 0.62 m: distance decides
    assert compare(c, a, LF) == 1
    d = dict(a, **{"driven_lanedir_consec": 5.3, "survival_time": 59.0, "deviation-center-line": 1.004})
    assert compare(a, d, LF) == 0  # every score within its tolerance: a tie
    e = dict(a, **{"deviation-center-line": 0.9})  # lower is better, 0.1 > 0.00585
    assert compare(e, a, LF) == 1


def test_a_difference_of_exactly_the_tolerance_ties():
    scores = [Score("x", True, 0.5)]
    assert compare({"x": 1.5}, {"x": 1.0}, scores) == 0
    assert compare({"x": 1.75}, {"x": 1.0}, scores) == 1


def test_rank_shares_ranks_for_ties_and_is_order_independent():
    scores = [Score("x", True, 0.62), Score("y", False, 0.1)]
    jobs = {"p": {"x": 1.0, "y": 0.5}, "q": {"x": 0.5, "y": 0.5}, "r": {"x": 0.0, "y": 0.5},
            "s": {"x": 0.0, "y": 0.2}}
    # p beats r and s (x differs by 1.0); q ties with everyone on x, and y ties p, q, r but s's
    # lower y beats q and r. Beaten: p 0 times, q 1 (s), r 2 (p, s), s 1 (p).
    ranked = rank(jobs, scores)
    assert [(r.name, r.rank) for r in ranked] == [("p", 1), ("q", 2), ("s", 2), ("r", 4)]
    assert [(r.name, r.rank) for r in rank(dict(reversed(list(jobs.items()))), scores)] == \
        [(r.name, r.rank) for r in ranked]


def test_a_cycle_of_semiorder_wins_is_a_tie():
    a = {"driven_lanedir_consec": 5.0, "survival_time": 60.0, "deviation-center-line": 0, "in-drivable-lane": 0}
    b = {"driven_lanedir_consec": 5.5, "survival_time": 50.0, "deviation-center-line": 0, "in-drivable-lane": 0}
    c = {"driven_lanedir_consec": 6.0, "survival_time": 30.0, "deviation-center-line": 0, "in-drivable-lane": 0}
    assert compare(a, b, LF) == 1 and compare(b, c, LF) == 1 and compare(c, a, LF) == 1
    assert {r.rank for r in rank({"a": a, "b": b, "c": c}, LF)} == {1}


def test_missing_scores_are_clear_errors_and_nan_loses():
    with pytest.raises(ValueError, match="'j2' has no score 'y'"):
        rank({"j1": {"x": 1, "y": 1}, "j2": {"x": 1}}, [Score("x", True, 0), Score("y", True, 0)])
    ranked = rank({"bad": {"x": float("nan")}, "good": {"x": 0.0}}, [Score("x", True, 0.1)])
    assert [r.name for r in ranked] == ["good", "bad"]
    with pytest.raises(ValueError, match="tolerance"):
        Score("x", True, -1)


def test_median_scores():
    eps = [{"survival_time": 10.0}, {"survival_time": 30.0}, {"survival_time": 20.0}]
    assert median_scores(eps, ["survival_time"]) == {"survival_time": 20.0}
