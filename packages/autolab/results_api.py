"""The results part of /api/autolab/: a job's metrics and scores, and the repeatability tables
across jobs (thin adapters over metrics_service and compare)."""

from __future__ import annotations

from typing import Any, Literal

from flask import Response
from pydantic import BaseModel, Field

from dashboard.api import ApiBlueprint, Invalid, NotFound

from . import compare
from .metrics_service import JobMetrics

MAX_COMPARED = 50


class Summary(BaseModel):
    mean: float | None
    std: float | None = Field(description="sample standard deviation (n - 1); None below two values")
    n: int


class ScoreValue(BaseModel):
    metric: str
    direction: Literal["higher", "lower"]
    tolerance: float
    statistic: str
    value: float | None


class EpisodeMetrics(BaseModel):
    index: int
    state: str
    active: list[str]
    robot: dict[str, dict[str, float | None]]


class MetricsView(BaseModel):
    episodes: list[EpisodeMetrics]
    summary: dict[str, Summary] = Field(description="over the completed episodes' active robots")
    scores: list[ScoreValue] = Field(description="the experiment's scores, in priority order")
    active: list[str]
    units: dict[str, str]


class CompareQuery(BaseModel):
    jobs: str = Field(pattern=r"^\d+(,\d+)*$", description="job ids, comma separated")
    format: Literal["json", "csv"] = "json"


class TableRow(BaseModel):
    group: dict[str, Any]
    n: int
    metrics: dict[str, Summary]


class Ranked(BaseModel):
    job: str
    rank: int
    scores: dict[str, float | None]


class Repeatability(BaseModel):
    jobs: list[dict[str, Any]]
    metrics: list[str]
    units: dict[str, str]
    tables: dict[str, list[TableRow]] = Field(description="same_robot, robots, labs (the thesis' three tables)")
    ranking: list[Ranked]


def job_identity(job: dict) -> dict:
    return {"id": job["id"], "experiment": job["experiment"], "agent": job["agent"], "map": job["definition"]["map"]}


def repeatability(store, metrics: JobMetrics, job_ids: list[int]) -> dict:
    """The tables over the given jobs (NotFound naming a missing one)."""
    pairs = []
    for job_id in job_ids:
        job = store.job(job_id, full=True)
        if job is None:
            raise NotFound(f"no job {job_id}")
        pairs.append((job_identity(job), metrics.job(job_id)))
    return compare.repeatability(pairs)


def create_results_blueprint(console) -> ApiBlueprint:
    api = ApiBlueprint("autolab_results", __name__)
    view = console.package.permission("view")

    @api.get("/jobs/<int:job_id>/metrics", permission=view, response=MetricsView,
             summary="Every robot's metrics per episode, their summary and the experiment's scores")
    def job_metrics(job_id: int):
        console.jobs.view(job_id)  # 404 for an unknown job
        return console.metrics.job(job_id)

    @api.get("/compare", permission=view, query=CompareQuery, response=Repeatability,
             summary="Repeatability tables (same robot, several robots, several labs) over jobs; ?format=csv")
    def compare_jobs(query: CompareQuery):
        ids = list(dict.fromkeys(int(i) for i in query.jobs.split(",")))
        if len(ids) > MAX_COMPARED:
            raise Invalid(f"compare at most {MAX_COMPARED} jobs, not {len(ids)}", code="too_many_jobs")
        table = repeatability(console.store, console.metrics, ids)
        if query.format == "csv":
            name = "repeatability-" + "-".join(map(str, ids)) + ".csv"
            return Response(compare.to_csv(table), mimetype="text/csv",
                            headers={"Content-Disposition": f'attachment; filename="{name}"'})
        return table

    return api
