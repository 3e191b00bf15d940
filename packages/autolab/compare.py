"""Repeatability tables over jobs chosen by the operator, laid out like the DUCKIENet thesis'
three: the same robot (each job's repetitions on one robot), several robots (the same agent on
different robots, pooled per robot and over all), several labs (per map, and over all). Each
cell is the mean and sample standard deviation of a metric over the counted episodes."""

from __future__ import annotations

import csv
import io

from .metrics_service import COUNTED, metric_keys, metric_units, ranking, summary

TABLES = ("same_robot", "robots", "labs")
ALL = "all"


def samples(job: dict, metrics: dict) -> list[dict]:
    """One sample per counted episode and active robot: {job, robot, lab, values}."""
    return [{"job": job["id"], "robot": name, "lab": job["map"], "values": episode["robot"][name]}
            for episode in metrics["episodes"] if episode["state"] == COUNTED for name in episode["active"]]


def _row(group: dict, rows: list[dict]) -> dict:
    return {"group": group, "n": len(rows), "metrics": {k: summary(r["values"][k] for r in rows) for k in metric_keys()}}


def _grouped(all_samples: list[dict], by: tuple[str, ...], pooled: bool) -> list[dict]:
    groups: dict[tuple, list[dict]] = {}
    for s in all_samples:
        groups.setdefault(tuple(s[k] for k in by), []).append(s)
    rows = [_row(dict(zip(by, key)), rows) for key, rows in sorted(groups.items(), key=lambda kv: str(kv[0]))]
    if pooled and len(groups) > 1:
        rows.append(_row(dict.fromkeys(by, ALL), all_samples))
    return rows


def repeatability(jobs: list[tuple[dict, dict]]) -> dict:
    """``jobs``: (job {id, experiment, agent, map}, its metrics view) pairs -> the three tables,
    the jobs' ranking and the metrics' units."""
    pooled = [s for job, metrics in jobs for s in samples(job, metrics)]
    return {
        "jobs": [{**job, "scores": metrics["scores"]} for job, metrics in jobs],
        "metrics": list(metric_keys()), "units": metric_units(),
        "tables": {"same_robot": _grouped(pooled, ("job", "robot"), pooled=False),
                   "robots": _grouped(pooled, ("robot",), pooled=True),
                   "labs": _grouped(pooled, ("lab",), pooled=True)},
        "ranking": ranking({str(job["id"]): metrics["scores"] for job, metrics in jobs}),
    }


def to_csv(table: dict) -> str:
    """The three tables as one CSV: table, group, n, then mean and std of every metric (with units)."""
    keys = metric_keys()
    out = io.StringIO()
    writer = csv.writer(out)
    writer.writerow(["table", "group", "n", *[f"{k} {stat} ({table['units'][k]})" for k in keys
                                              for stat in ("mean", "std")]])
    for name in TABLES:
        for row in table["tables"][name]:
            group = " ".join(f"{k}={v}" for k, v in row["group"].items())
            cells = [row["metrics"][k][stat] for k in keys for stat in ("mean", "std")]
            writer.writerow([name, group, row["n"], *["" if c is None else f"{c:.6g}" for c in cells]])
    return out.getvalue()
