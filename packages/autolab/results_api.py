"""The results part of /api/autolab/: a job's metrics and scores, and the repeatability tables
across jobs (thin adapters over metrics_service and compare)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from flask import Response, render_template, send_file, url_for
from pydantic import BaseModel, Field

from dashboard.api import ApiBlueprint, Invalid, NotFound

if TYPE_CHECKING:  # the metrics, tables and reports are loaded with the first request for them (issue 18)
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
    jobs: str = Field(pattern=r"^\d{1,12}(,\d{1,12})*$", max_length=700, description="job ids, comma separated")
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
    from . import compare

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
            from . import compare

            name = "repeatability-" + "-".join(map(str, ids)) + ".csv"
            return Response(compare.to_csv(table), mimetype="text/csv",
                            headers={"Content-Disposition": f'attachment; filename="{name}"'})
        return table

    @api.get("/jobs/<int:job_id>/report", permission=view, summary="The job's report page (HTML)")
    def job_report(job_id: int):
        from . import report

        content = report.build(console.store, console.metrics, console.jobs_dir, console.jobs.view(job_id))
        return Response(render_report(console.package, content), mimetype="text/html")

    @api.get("/jobs/<int:job_id>/episodes/<int:index>/files/<name>", permission=view,
             summary="One of an episode's files (AIDO logs, trajectory JSON or CSV, commands, ...)")
    def episode_file(job_id: int, index: int, name: str):
        from . import report

        console.jobs.view(job_id)
        episode = console.store.episode(job_id, index)
        if episode is None:
            raise NotFound(f"episode {index} of job {job_id}")
        folder = Path(episode["folder"])
        if name == "trajectory.csv" and (folder / "trajectory.json").exists():
            trajectory = json.loads((folder / "trajectory.json").read_text())
            return Response(report.trajectory_csv(trajectory), mimetype="text/csv",
                            headers={"Content-Disposition": f'attachment; filename="job{job_id}-ep{index}-trajectory.csv"'})
        if not report.DOWNLOADABLE.match(name) or not (folder / name).is_file():
            raise NotFound(f"episode {index} of job {job_id} has no file {name!r}")
        return send_file(folder / name, as_attachment=True, download_name=f"job{job_id}-ep{index}-{name}")

    @api.get("/jobs/<int:job_id>/episodes/<int:index>/recording.rrd", permission=view,
             summary="The episode's rerun recording (camera frames, poses, commands, metrics, lighting)")
    def episode_recording(job_id: int, index: int):
        from .recording import FILE as RECORDING

        console.jobs.view(job_id)
        episode = console.store.episode(job_id, index)
        path = Path(episode["folder"]) / RECORDING if episode is not None else None
        if path is None or not path.is_file():
            raise NotFound(f"episode {index} of job {job_id} has no recording")
        return send_file(path, mimetype="application/octet-stream", as_attachment=True,
                         download_name=f"job{job_id}-episode{index}.rrd")

    return api


def render_report(package, content: dict) -> str:
    job_id = content["job"]["id"]
    page = next((p for p in package.manifest.pages if p.id == "lab"), None)  # the menu entry it belongs to
    data = {"map": content["map"], "metrics": list(content["table"]["metrics"]), "units": content["metrics"]["units"],
            "active": content["metrics"]["active"],
            "robots": sorted({n for e in content["episodes"] if e["trajectory"] for n in e["trajectory"]["robots"]}),
            "episodes": [{"index": e["index"], "robots": e["trajectory"]["robots"],
                          "series": _active_series(e["series"], content["metrics"]["active"])}
                         for e in content["episodes"] if e["trajectory"]]}
    urls = {"compare_csv": url_for("autolab_results.compare_jobs", jobs=str(job_id), format="csv"),
            "file": url_for("autolab_results.episode_file", job_id=job_id, index=0, name="NAME")
            .replace("/episodes/0/", "/episodes/INDEX/"),
            # the viewer loads the recording from the dashboard's own route (same origin, same session)
            "viewer": url_for("autolab_mount.viewer_files", subpath="",
                              url=url_for("autolab_results.episode_recording", job_id=job_id, index=0, _external=True)
                              .replace("/episodes/0/", "/episodes/INDEX/"))}
    return render_template("autolab/report.html", package=package, page=page, embed=False, layout="base.html",
                           r=content, data=data, urls=urls)


def _active_series(series: dict | None, active: list[str]) -> dict | None:
    if not series:
        return None
    return next((series[name] for name in active if name in series), None)
