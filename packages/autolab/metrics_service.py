"""Metrics of a job: the Duckietown lane-following metrics and MPD/MOD of every robot in every
episode, computed from the stored trajectories on the map the job ran on, kept next to them
(``metrics.json``, recomputed when the trajectory changes), and the experiment's scores.
Definitions: docs/metrics.md; the job's views: docs/autolab.md."""

from __future__ import annotations

import json
import math
import statistics
from pathlib import Path
from typing import Callable, Iterable

from dashboard import api

from .definitions import Experiment, Role

MPD, MOD = "mpd", "mod"
CACHE_VERSION = 1
MAP_FILE = "map.json"  # in the job's folder: the map as the robots described it when the job ran
COUNTED = "completed"  # only completed episodes enter summaries and scores (the others' data is not trusted)


# duckietown_map (``api.maps``) is loaded on first use: it brings numpy (~15 MiB), which a started
# dashboard does not need until a job's metrics are computed (a robot's memory, issue 18)
def metric_keys() -> tuple[str, ...]:
    return (*api.maps.METRIC_KEYS, MPD, MOD)


def metric_units() -> dict[str, str]:
    return {**api.maps.METRIC_UNITS, MPD: "m", MOD: "deg"}


def __getattr__(name: str):
    """``maps``, ``KEYS`` and ``UNITS`` as module attributes, loaded when first asked for."""
    if name == "maps":
        return api.maps
    if name == "KEYS":
        return metric_keys()
    if name == "UNITS":
        return metric_units()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def pose_log(poses: list[dict]) -> list[tuple[float, float, float, float]]:
    """(t, x, y, yaw) rows with rising times: a pose stored twice at one time (the same
    localization sample, or two within the trajectory's 0.1 ms rounding) counts once."""
    log: list[tuple[float, float, float, float]] = []
    for p in poses:
        if not log or p["t"] > log[-1][0]:
            log.append((p["t"], p["x"], p["y"], p["yaw"]))
    return log


def robot_metrics(m: api.maps.DuckietownMap, poses: list[dict]) -> dict[str, float | None]:
    """The metrics of one robot's poses [{t, x, y, yaw}] (None where a metric has no value:
    MPD/MOD of a robot that was never in a lane, any metric of fewer than two poses)."""
    log = pose_log(poses)
    if len(log) < 2:
        return dict.fromkeys(metric_keys())
    values: dict[str, float | None] = dict(api.maps.episode_metrics(m, log).as_dict())
    try:
        deviation = api.maps.mpd_mod(m, log)
        values[MPD], values[MOD] = deviation.mpd, deviation.mod
    except api.maps.DeviationError:
        values[MPD] = values[MOD] = None
    return values


def robot_series(m: api.maps.DuckietownMap, poses: list[dict]) -> dict:
    """Every metric's running total at each pose time, for plots: {t: [...], KEY: [...]}."""
    log = pose_log(poses)
    if len(log) < 2:
        return {"t": [p["t"] for p in poses], **{k: [0.0] * len(poses) for k in api.maps.METRIC_KEYS}}
    series = api.maps.metric_series(m, log)
    return {"t": series.t.round(4).tolist(),
            **{k: [round(v, 6) for v in series.cumulative(k).tolist()] for k in api.maps.METRIC_KEYS}}


def summary(values: Iterable[float | None]) -> dict:
    """Mean and sample standard deviation (n - 1; None below two values) of the known values."""
    known = [v for v in values if v is not None and math.isfinite(v)]
    return {"mean": statistics.fmean(known) if known else None,
            "std": statistics.stdev(known) if len(known) > 1 else None, "n": len(known)}


STATISTICS = {"median": statistics.median, "mean": statistics.fmean, "min": min, "max": max}


def scoring(experiment: Experiment, tile_size: float) -> list[dict]:
    """The experiment's scores in priority order; without any, AI-DO lane following's (on medians)."""
    if experiment.scoring:
        return [{"metric": s.metric, "direction": s.direction, "tolerance": s.tolerance, "statistic": s.statistic}
                for s in experiment.scoring]
    return [{"metric": s.key, "direction": "higher" if s.higher_is_better else "lower", "tolerance": s.tolerance,
             "statistic": "median"} for s in api.maps.aido_lf_scores(tile_size)]


def scores(rules: list[dict], samples: list[dict[str, float | None]]) -> list[dict]:
    """Each score's value: its statistic over the samples (one per counted episode and active robot);
    None when no sample has it (it then loses to any number in a ranking)."""
    out = []
    for rule in rules:
        known = [s[rule["metric"]] for s in samples if s.get(rule["metric"]) is not None]
        out.append({**rule, "value": STATISTICS[rule["statistic"]](known) if known else None})
    return out


def ranking(jobs: dict[str, list[dict]]) -> list[dict]:
    """Jobs (name -> their scores) ranked as a lexicographic semiorder on the first job's rules:
    [{job, rank, scores}], best first; equal ranks tie within the tolerances."""
    if not jobs:
        return []
    rules = next(iter(jobs.values()))
    order = [api.maps.Score(r["metric"], r["direction"] == "higher", r["tolerance"]) for r in rules]
    values = {name: {r["metric"]: math.nan for r in rules} | {s["metric"]: math.nan if s["value"] is None else s["value"]
                                                            for s in scored}
              for name, scored in jobs.items()}
    return [{"job": r.name, "rank": r.rank, "scores": {k: None if math.isnan(v) else v for k, v in r.scores.items()}}
            for r in api.maps.rank(values, order)]


def as_gd1(described: dict) -> dict:
    """A map as a robot describes it, in gd1: the robots give ground tiles an orientation too
    ("floor/E"), which gd1 has only for road tiles."""
    tiles = [[cell if cell.split("/")[0] in api.maps.DRIVABLE_KINDS else cell.split("/")[0] for cell in row]
             for row in described["tiles"]]
    return {**described, "tiles": tiles}


class JobMetrics:
    """The metrics views of stored jobs (their folders under ``jobs_dir``). ``lab_map()`` is the
    lab's map now: the fallback for a job folder without its map.json."""

    def __init__(self, store, jobs_dir: Path, lab_map: Callable[[], object]):
        self.store, self.jobs_dir, self.lab_map = store, jobs_dir, lab_map

    def described_map(self, job_id: int, name: str) -> dict | None:
        """The map a job ran on, as the robots described it (tiles, tile_size, name)."""
        path = self.jobs_dir / str(job_id) / MAP_FILE
        if path.exists():
            return json.loads(path.read_text())
        now = self.lab_map()
        return now.describe() if now is not None and now.name == name else None

    def map_of(self, job_id: int, name: str) -> api.maps.DuckietownMap | None:
        described = self.described_map(job_id, name)
        return None if described is None else api.maps.parse_map(as_gd1(described), name)

    def _trajectory(self, episode: dict) -> dict | None:
        path = Path(episode["folder"]) / "trajectory.json"
        return json.loads(path.read_text()) if path.exists() else None

    def episode(self, job_id: int, episode: dict) -> dict[str, dict] | None:
        """{robot: {metric: value}} of one stored episode, or None without a trajectory or map."""
        folder = Path(episode["folder"])
        trajectory_file, cache = folder / "trajectory.json", folder / "metrics.json"
        if not trajectory_file.exists():
            return None
        stamp = trajectory_file.stat().st_mtime_ns
        if cache.exists():
            cached = json.loads(cache.read_text())
            if cached.get("version") == CACHE_VERSION and cached.get("trajectory_mtime_ns") == stamp:
                return cached["robots"]
        trajectory = json.loads(trajectory_file.read_text())
        m = self.map_of(job_id, trajectory["map"])
        if m is None:
            return None
        robots = {name: robot_metrics(m, poses) for name, poses in sorted(trajectory["robots"].items())}
        cache.write_text(json.dumps({"version": CACHE_VERSION, "trajectory_mtime_ns": stamp, "robots": robots}))
        return robots

    def series(self, job_id: int, episode: dict) -> dict[str, dict] | None:
        """{robot: {t, METRIC: running totals}} of one stored episode, for plots."""
        trajectory = self._trajectory(episode)
        m = self.map_of(job_id, trajectory["map"]) if trajectory else None
        if m is None:
            return None
        return {name: robot_series(m, poses) for name, poses in sorted(trajectory["robots"].items())}

    def job(self, job_id: int) -> dict:
        """{episodes, summary, scores, active, units} of a stored job (the caller checked it exists)."""
        job = self.store.job(job_id, full=True)
        experiment = Experiment.model_validate(job["definition"])
        active_slots = [s.id for s in experiment.robots if s.role is Role.active]
        episodes, samples, active = [], [], set()
        for row in self.store.episodes(job_id):
            active |= {row["robots"][slot] for slot in active_slots if slot in row["robots"]}
            robots = self.episode(job_id, row)
            if robots is None:
                continue
            mine = [row["robots"][slot] for slot in active_slots if row["robots"].get(slot) in robots]
            episodes.append({"index": row["idx"], "state": row["state"], "active": mine, "robot": robots})
            if row["state"] == COUNTED:
                samples += [robots[name] for name in mine]
        described = self.described_map(job_id, experiment.map) or {}
        rules = scoring(experiment, float(described.get("tile_size", 0.585)))
        return {"episodes": episodes, "summary": {k: summary(s[k] for s in samples) for k in metric_keys()},
                "scores": scores(rules, samples), "active": sorted(active), "units": metric_units()}
