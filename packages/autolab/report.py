"""A job's report: everything the report page shows, gathered from the job's records and folder
(identification, steps with their compliance and environment reports, trajectories, metric
series, scores, the repeatability table, the files to download)."""

from __future__ import annotations

import csv
import io
import json
import re
from datetime import datetime, timezone
from pathlib import Path

from . import compare
from .metrics_service import JobMetrics

# the files of an episode's folder that may be downloaded (docs/autolab.md lists them)
DOWNLOADABLE = re.compile(r"^(trajectory\.json|commands\.json|frames\.json|events\.json|metrics\.json|"
                          r"recording\.rrd|aido-[A-Za-z0-9_.-]+\.cbor|agent-[A-Za-z0-9_.-]+\.log)$")


def when(t: float | None) -> str:
    return "" if t is None else datetime.fromtimestamp(t, timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC")


def episode_files(folder: Path) -> list[dict]:
    if not folder.is_dir():
        return []
    return [{"name": p.name, "size": p.stat().st_size} for p in sorted(folder.iterdir())
            if p.is_file() and DOWNLOADABLE.match(p.name)]


def trajectory_csv(trajectory: dict) -> str:
    """robot, t (s), x (m), y (m), yaw (rad): one row per pose."""
    out = io.StringIO()
    writer = csv.writer(out)
    writer.writerow(["robot", "t", "x", "y", "yaw"])
    for robot, poses in sorted(trajectory["robots"].items()):
        for p in poses:
            writer.writerow([robot, p["t"], p["x"], p["y"], p["yaw"]])
    return out.getvalue()


def _read_json(path: Path):
    return json.loads(path.read_text()) if path.exists() else None


def build(store, metrics: JobMetrics, jobs_dir: Path, job_view: dict) -> dict:
    """The report's content for one job (``job_view``: Jobs.view of it)."""
    job_id = job_view["id"]
    full = store.job(job_id, full=True)
    definition = full["definition"]
    folder = jobs_dir / str(job_id)
    view = metrics.job(job_id)
    episodes = []
    for row in store.episodes(job_id):
        trajectory = _read_json(Path(row["folder"]) / "trajectory.json")
        episodes.append({"index": row["idx"], "state": row["state"], "termination": row["termination"],
                         "reason": row["reason"], "started": when(row["started_at"]), "ended": when(row["ended_at"]),
                         "trajectory": trajectory, "series": metrics.series(job_id, row) if trajectory else None,
                         "files": episode_files(Path(row["folder"]))})
    table = compare.repeatability([({"id": job_id, "experiment": full["experiment"], "agent": full["agent"],
                                     "map": definition["map"]}, view)])
    slots = {s["id"]: s for s in definition["robots"]}
    assigned = next((s["detail"] for s in job_view["steps"] if s["step"] == "assign"), {})
    hardware = _read_json(folder / "robots.json") or {}
    robots = [{"slot": slot, "role": slots[slot]["role"], "name": name, "hardware": hardware.get(name, {})}
              for slot, name in assigned.items() if slot in slots]
    return {
        "job": job_view, "definition": definition, "robots": robots, "operator": full["created_by"],
        "times": {"submitted": when(full["created_at"]), "started": when(full["started_at"]),
                  "finished": when(full["finished_at"])},
        "map": metrics.described_map(job_id, definition["map"]),
        "steps": [{**s, "when": when(s["at"])} for s in job_view["steps"]],
        "compliance": _read_json(folder / "compliance.json"), "environment": _read_json(folder / "environment.json"),
        "metrics": view, "table": table, "episodes": episodes,
    }
