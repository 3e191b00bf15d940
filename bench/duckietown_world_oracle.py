"""duckietown-world's answers, for bench/duckietown_world_agreement.py (runs in .venv-dtworld, Python 3.8).

Reads one JSON document on stdin:
  {"map": PATH, "poses": [[x, y, yaw], ...], "trajectories": [[[t, x, y, yaw], ...], ...]}
and writes one JSON document on stdout:
  {"tile_size": ts,
   "poses": [[{"start": [x, y, theta], "end": [...], "lateral": m, "relative_heading": rad,
               "along_lane": m}, ...], ...],   # the valid lane poses of each pose, in metres
   "metrics": [{name: total}, ...]}            # evaluate_rules' totals per trajectory

Lengths come out in metres (duckietown-world's lane frames are in tile units: times tile_size).
"""

import json
import sys

import geometry as geo
import numpy as np
import yaml

from duckietown_world.geo import SE2Transform
from duckietown_world.rules import evaluate_rules
from duckietown_world.seqs import SampledSequence
from duckietown_world.world_duckietown.map_loading import construct_map
from duckietown_world.world_duckietown.tile import get_lane_poses


def world_pose(matrix):
    tas = geo.translation_angle_scale_from_E2(matrix)
    return [float(tas.translation[0]), float(tas.translation[1]), float(tas.angle)]


def lane_poses(dw, tile_size, x, y, yaw):
    q = geo.SE2_from_translation_angle([x, y], yaw)
    out = []
    for r in get_lane_poses(dw, q):
        m = r.lane_segment_transform.asmatrix2d().m
        cps = r.lane_segment.control_points
        lp = r.lane_pose
        out.append({
            "start": world_pose(np.dot(m, cps[0].as_SE2())),
            "end": world_pose(np.dot(m, cps[-1].as_SE2())),
            "lateral": float(lp.lateral) * tile_size,
            "relative_heading": float(lp.relative_heading),
            "along_lane": float(lp.along_lane) * tile_size,
        })
    return out


def metrics(dw, log):
    ts = [float(row[0]) for row in log]
    poses = [SE2Transform([row[1], row[2]], row[3]) for row in log]
    seq = SampledSequence[SE2Transform](ts, poses)
    interval = SampledSequence[float](ts, ts)
    results = evaluate_rules(seq, interval, dw, "ego")
    totals = {}
    for rule, result in results.items():
        for name, em in result.metrics.items():
            totals["/".join((rule,) + name)] = float(em.total)
    return totals


def main():
    request = json.load(sys.stdin)
    with open(request["map"]) as f:
        data = yaml.safe_load(f)
    dw = construct_map(data)
    tile_size = float(data["tile_size"])
    answer = {
        "tile_size": tile_size,
        "poses": [lane_poses(dw, tile_size, *p) for p in request.get("poses", [])],
        "metrics": [metrics(dw, log) for log in request.get("trajectories", [])],
    }
    json.dump(answer, sys.stdout)


if __name__ == "__main__":
    main()
