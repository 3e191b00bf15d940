"""Duckietown maps, lane geometry and lane-following metrics, from the map alone.

A pure library (numpy and PyYAML only), used by the Autolab console (the simulator still has its
own map reader in robot_agent/backends/sim/world.py):

- ``load_map`` / ``parse_map``: gd1 map files (tiles, orientations, tile size, start poses);
- ``DuckietownMap.lanes``: the right-hand lanes of every drivable tile as SE(2) arcs;
- ``lane_pose``: where a pose is relative to its lane (lateral, heading, along, inside);
- ``episode_metrics``: the Duckietown lane-following metrics of a pose log;
- ``mpd_mod``: mean position / orientation deviation against a reference trajectory;
- ``rank``: a lexicographic semiorder over score vectors.

Definitions, units and worked examples: docs/metrics.md.
"""

from .deviation import Deviation, DeviationError, LaneProfile, lane_profile, mpd_mod
from .gd1 import (
    DRIVABLE_KINDS, LANE_CENTER_OFFSET, LANE_WIDTH, DuckietownMap, MapError, Tile, load_map, parse_map,
    right_lane_pose,
)
from .lane_pose import LanePose, lane_pose, lane_poses, project
from .lanes import Arc, LaneGraph, LaneSegment, tile_lanes
from .metrics import (
    METRIC_KEYS, METRIC_UNITS, EpisodeMetrics, MetricSeries, PoseLogError, episode_metrics, leaves_road_at,
    metric_series,
)
from .ranking import Ranked, Score, aido_lf_scores, compare, median_scores, rank
from .se2 import Pose

__all__ = [
    "Arc", "DRIVABLE_KINDS", "Deviation", "DeviationError", "DuckietownMap", "EpisodeMetrics",
    "LANE_CENTER_OFFSET", "LANE_WIDTH", "LaneGraph", "LanePose", "LaneProfile", "LaneSegment",
    "METRIC_KEYS", "METRIC_UNITS", "MapError", "MetricSeries", "Pose", "PoseLogError", "Ranked",
    "Score", "Tile", "aido_lf_scores", "compare", "episode_metrics", "lane_pose", "lane_poses",
    "lane_profile", "leaves_road_at", "load_map", "median_scores", "metric_series", "mpd_mod",
    "parse_map", "project", "rank", "right_lane_pose", "tile_lanes",
]
