"""Agreement of duckietown_map with duckietown-world (the Duckietown challenges' own implementation).

Samples random poses on both bundled maps (robot_agent/maps/loop.yaml and intersections.yaml),
computes every valid lane pose (lateral, relative heading, distance along the lane) with both
implementations (also at every sample of the drives below), pairs them by lane (same start and
end control poses) and reports the largest differences; then scores a few random drives with
both and compares the episode metrics.

duckietown-world needs Python 3.8, so it runs in .venv-dtworld (scripts/setup-dtworld-env.sh)
as a child process (bench/duckietown_world_oracle.py) fed JSON on stdin.

    .venv/bin/python bench/duckietown_world_agreement.py [--poses 150] [--uniform 100] [--drives 3]
        [--drive-seconds 20] [--seed 1] [--json bench/out/duckietown_world_agreement.json]

Exit status 1 when any compared quantity differs by more than 1 % (see TOLERANCE).
"""

from __future__ import annotations

import argparse
import json
import math
import random
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from duckietown_map import episode_metrics, load_map  # noqa: E402
from duckietown_map.metrics import valid_lane_poses  # noqa: E402
from duckietown_map.se2 import Pose, compose, wrap_angle  # noqa: E402

MAPS = [ROOT / "robot_agent" / "maps" / "loop.yaml", ROOT / "robot_agent" / "maps" / "intersections.yaml"]
ORACLE_PYTHON = ROOT / ".venv-dtworld" / "bin" / "python"
ORACLE = ROOT / "bench" / "duckietown_world_oracle.py"
# "Within 1 %": a difference counts as agreeing when it is at most 1 % of the value, or below
# the floor (a relative error of a value near zero says nothing).
TOLERANCE = 0.01
FLOORS = {"lateral": 1e-4, "relative_heading": math.radians(0.01), "along_lane": 1e-4}  # m, rad, m
# duckietown-world metric name -> ours, and the factor that brings theirs to our unit.
METRIC_NAMES = {
    "survival_time": ("survival_time", 1.0),
    "driving-distance/driven_any": ("driven_any", 1.0),
    "driving-distance/driven_lanedir": ("driven_lanedir", 1.0),
    "driving-distance-consecutive/driven_lanedir_consec": ("driven_lanedir_consec", 1.0),
    "deviation-center-line": ("deviation-center-line", None),  # tile-units*s: times tile_size
    "deviation-heading": ("deviation-heading", 1.0),
    "in-drivable-lane": ("in-drivable-lane", 1.0),
}


def oracle(map_path: Path, poses, trajectories) -> dict:
    if not ORACLE_PYTHON.exists():
        sys.exit(f"{ORACLE_PYTHON} is missing: run scripts/setup-dtworld-env.sh first")
    request = json.dumps({"map": str(map_path), "poses": poses, "trajectories": trajectories})
    out = subprocess.run([str(ORACLE_PYTHON), str(ORACLE)], input=request, capture_output=True, text=True,
                         timeout=1800, check=False)
    if out.returncode != 0:
        sys.exit(f"the duckietown-world oracle failed:\n{out.stderr[-3000:]}")
    return json.loads(out.stdout)


def lane_guided_poses(m, rng: random.Random, n: int):
    """Poses near a random lane: the usual case, where lateral/heading/along are defined."""
    segments = m.lanes.segments
    poses = []
    for _ in range(n):
        seg = rng.choice(segments)
        centre = seg.pose_at(rng.uniform(0, seg.length))
        lateral = rng.uniform(-0.6, 0.6) * seg.width
        p = compose(centre, Pose(0.0, lateral, math.radians(rng.uniform(-100, 100))))
        poses.append([p.x, p.y, p.theta])
    return poses


def uniform_poses(m, rng: random.Random, n: int):
    w, h = m.size
    return [[rng.uniform(0, w), rng.uniform(0, h), rng.uniform(-math.pi, math.pi)] for _ in range(n)]


def random_drive(m, rng: random.Random, seconds: float = 20.0, rate: float = 10.0, speed: float = 0.25):
    """A weaving drive along the lanes (random turns at intersections), as a pose log.

    Some weave wider than the lane (0.11 m half width) and every 7 s it backs up for 1 s, so
    time out of the lane and negative lane distance are compared too."""
    seg = rng.choice(m.lanes.segments)
    along = rng.uniform(0, seg.length)
    amp, period, phase = rng.uniform(0.01, 0.16), rng.uniform(2, 6), rng.uniform(0, 2 * math.pi)
    log = []
    for k in range(int(seconds * rate)):
        t = k / rate
        while along >= seg.length:
            along -= seg.length
            seg = rng.choice(m.lanes.successors[seg.id])
        centre = seg.pose_at(along)
        lateral = amp * math.sin(2 * math.pi * t / period + phase)
        heading = 0.3 * math.cos(2 * math.pi * t / period + phase) + rng.gauss(0, 0.05)
        p = compose(centre, Pose(0.0, lateral, heading))
        log.append([t, p.x, p.y, wrap_angle(p.theta)])
        step = speed / rate * (1 + rng.uniform(-0.2, 0.2))
        # Backing up stops 1 mm short of the lane's start, not on the tile seam itself: exactly
        # on a seam, duckietown-world's answer turns on the float32 rounding of its control poses.
        along = max(0.001, along - step) if t % 7 >= 6 else along + step
    return log


def same_pose(a, b, eps=1e-6) -> bool:
    return (abs(a[0] - b[0]) < eps and abs(a[1] - b[1]) < eps
            and abs(wrap_angle(a[2] - b[2])) < 1e-6)


def agrees(ours: float, theirs: float, floor: float) -> bool:
    return abs(ours - theirs) <= max(TOLERANCE * abs(theirs), floor)


def compare_poses(m, poses, answers):
    stats = {"poses": len(poses), "valid_in_both": 0, "valid_sets_differ": 0, "pairs": 0,
             "max_abs": {k: 0.0 for k in FLOORS}, "max_rel": {k: 0.0 for k in FLOORS},
             "disagreements": {k: 0 for k in FLOORS}, "examples": []}
    for pose, theirs in zip(poses, answers):
        ours = valid_lane_poses(m, *pose)
        if bool(ours) and bool(theirs):
            stats["valid_in_both"] += 1
        matched = 0
        for t in theirs:
            mine = next((o for o in ours if same_pose(o.segment.start, t["start"])
                         and same_pose(o.segment.end, t["end"])), None)
            if mine is None:
                continue
            matched += 1
            stats["pairs"] += 1
            for key in FLOORS:
                a, b = getattr(mine, key), t[key]
                d = abs(wrap_angle(a - b)) if key == "relative_heading" else abs(a - b)
                stats["max_abs"][key] = max(stats["max_abs"][key], d)
                if abs(b) > 10 * FLOORS[key]:
                    stats["max_rel"][key] = max(stats["max_rel"][key], d / abs(b))
                if d > max(TOLERANCE * abs(b), FLOORS[key]):
                    stats["disagreements"][key] += 1
                    if len(stats["examples"]) < 5:
                        stats["examples"].append({"pose": pose, "lane": mine.segment.id, key: [a, b]})
        if matched != len(theirs) or matched != len(ours):
            stats["valid_sets_differ"] += 1
            if len(stats["examples"]) < 5:
                stats["examples"].append({"pose": pose, "ours": [o.segment.id for o in ours],
                                          "theirs": [[t["start"], t["end"]] for t in theirs]})
    return stats


def compare_metrics(m, tile_size, drives, answers):
    rows = []
    for log, theirs in zip(drives, answers):
        ours = episode_metrics(m, log).as_dict()
        for their_name, (our_name, factor) in METRIC_NAMES.items():
            b = theirs[their_name] * (tile_size if factor is None else factor)
            a = ours[our_name]
            rows.append({"metric": our_name, "ours": a, "duckietown_world": b,
                         "agree": agrees(a, b, 1e-6)})
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--poses", type=int, default=150, help="lane-guided random poses per map")
    ap.add_argument("--uniform", type=int, default=100, help="uniform random poses per map")
    ap.add_argument("--drives", type=int, default=3, help="random drives per map")
    ap.add_argument("--drive-seconds", type=float, default=20.0, help="length of each drive")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--json", type=Path, help="also write the full report here")
    args = ap.parse_args(argv)
    rng = random.Random(args.seed)
    report, ok = {}, True
    for path in MAPS:
        m = load_map(path)
        poses = lane_guided_poses(m, rng, args.poses) + uniform_poses(m, rng, args.uniform)
        drives = [random_drive(m, rng, args.drive_seconds) for _ in range(args.drives)]
        samples = [list(row[1:]) for log in drives for row in log]  # the drives' poses too
        answer = oracle(path, poses + samples, drives)
        pose_stats = compare_poses(m, poses + samples, answer["poses"])
        pose_stats.update(random_poses=len(poses), drive_samples=len(samples))
        metric_rows = compare_metrics(m, answer["tile_size"], drives, answer["metrics"])
        report[path.name] = {"lane_poses": pose_stats, "metrics": metric_rows}
        ok &= not pose_stats["valid_sets_differ"] and not any(pose_stats["disagreements"].values())
        ok &= all(r["agree"] for r in metric_rows)
        print(f"== {path.name}: {pose_stats['random_poses']} random poses + {pose_stats['drive_samples']} drive "
              f"samples, valid in both {pose_stats['valid_in_both']}, "
              f"valid lane sets differ {pose_stats['valid_sets_differ']}, lane pairs {pose_stats['pairs']}")
        for key in FLOORS:
            unit = "rad" if key == "relative_heading" else "m"
            print(f"   {key:17s} max |diff| {pose_stats['max_abs'][key]:.3g} {unit}, "
                  f"max rel {100 * pose_stats['max_rel'][key]:.3g} %, "
                  f"outside 1 %: {pose_stats['disagreements'][key]}")
        for ex in pose_stats["examples"]:
            print("   example:", ex)
        print(f"   metrics on {len(drives)} drives of {args.drive_seconds:g} s at 10 Hz:")
        for r in metric_rows:
            print(f"   {r['metric']:22s} ours {r['ours']:10.5f}  duckietown-world {r['duckietown_world']:10.5f}"
                  f"  {'ok' if r['agree'] else 'DIFFERS'}")
        worst = max(abs(r["ours"] - r["duckietown_world"]) for r in metric_rows)
        print(f"   largest metric difference {worst:.3g}")
    print("agreement within 1 %:", "yes" if ok else "NO")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(report, indent=1))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
