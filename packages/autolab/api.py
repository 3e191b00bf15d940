"""The REST API at /api/autolab/: thin adapters over the console's services."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from pydantic import BaseModel, Field

from dashboard.api import ApiBlueprint, ApiError, ApiModel, audit, current_principal, not_found

from .lab import HostError


class RobotSlotInfo(BaseModel):
    id: str
    role: str
    pose: dict[str, float]
    passive_behaviour: str | None


class ExperimentInfo(BaseModel):
    id: str
    title: str
    description: str
    map: str
    duration_s: float
    robots: list[RobotSlotInfo]
    termination: dict[str, Any]
    environment: dict[str, Any]
    scoring: list[dict[str, Any]]


class AgentInfo(BaseModel):
    id: str
    kind: str
    image: str | None
    command: list[str] | None
    env: list[str] = Field(description="names of the variables set (never their values)")
    mounts: list[str] = Field(description="docker: host folders mounted in the container")
    source: str = Field(description="lab (the lab file) or database (dashboard autolab agents add)")


class JobBody(ApiModel):
    experiment: str = Field(min_length=1, max_length=64)
    agent: str = Field(min_length=1, max_length=64)
    repetitions: int = Field(1, ge=1, le=100)


class JobSummary(BaseModel):
    id: int
    experiment: str
    agent: str
    repetitions: int
    state: str
    reason: str
    created_by: str
    created_at: float
    started_at: float | None
    finished_at: float | None


class Step(BaseModel):
    episode: int | None
    step: str
    state: str
    reason: str
    detail: dict[str, Any]
    at: float


class Episode(BaseModel):
    index: int
    state: str
    termination: str | None
    reason: str
    robots: dict[str, str]
    started_at: float
    ended_at: float | None


class Job(JobSummary):
    steps: list[Step]
    episodes: list[Episode]


class PoseAt(BaseModel):
    t: float
    x: float
    y: float
    yaw: float


class Trajectory(BaseModel):
    map: str
    frame: str
    robots: dict[str, list[PoseAt]]


class LabRobot(BaseModel):
    name: str
    online: bool
    driving: bool
    estop: bool
    battery: float | None
    pose: dict[str, float] | None
    trail: list[list[float]]
    lights: float | None
    camera: str | None
    sim: bool
    latency_ms: float | None


class LabState(BaseModel):
    map: dict[str, Any] | None
    robots: list[LabRobot]
    lights: dict[str, Any]
    job: JobSummary | None
    t: float


class Reached(BaseModel):
    robots: list[str]


def create_blueprint(console) -> ApiBlueprint:
    api = ApiBlueprint("autolab", __name__)
    P = console.package.permission
    view, run = P("view"), P("run")

    def job_or_404(job_id: int) -> dict:
        return console.jobs.view(job_id)

    @api.get("/experiments", permission=view, response=list[ExperimentInfo],
             summary="The experiment definitions (bundled and the lab's own)")
    def list_experiments():
        return [e.summary() for e in console.experiments().values()]

    @api.get("/experiments/schema", permission=view, response=dict[str, Any],
             summary="The JSON schema of an experiment definition file")
    def experiment_schema():
        from .definitions import json_schema

        return json_schema()

    @api.get("/agents", permission=view, response=list[AgentInfo],
             summary="The agents an admin declared (lab file and `dashboard autolab agents add`)")
    def list_agents():
        return [a.public() for a in console.agents().values()]

    @api.post("/jobs", permission=run, body=JobBody, response=JobSummary, status=201,
              summary="Queue a job: an experiment run by an agent, a number of times")
    def submit_job(body: JobBody):
        job = console.jobs.submit(body.experiment, body.agent, body.repetitions, current_principal.name)
        audit("autolab_job_submit", str(job["id"]), experiment=body.experiment, agent=body.agent,
              repetitions=body.repetitions)
        return job

    @api.get("/jobs", permission=view, response=list[JobSummary], summary="The newest jobs first")
    def list_jobs():
        return console.jobs.list()

    @api.get("/jobs/<int:job_id>", permission=view, response=Job, summary="A job with its steps and episodes")
    def get_job(job_id: int):
        return job_or_404(job_id)

    @api.post("/jobs/<int:job_id>/abort", permission=run, response=JobSummary,
              summary="Abort a queued or running job (its robots stop)")
    def abort_job(job_id: int):
        job = console.jobs.abort(job_id, current_principal.name)
        audit("autolab_job_abort", str(job_id))
        return job

    @api.post("/jobs/<int:job_id>/confirm", permission=run, response=JobSummary,
              summary="Confirm that the real robots stand at their initial poses")
    def confirm_placement(job_id: int):
        job = job_or_404(job_id)
        waiting = job["state"] == "evaluating" and job["steps"] and job["steps"][-1]["state"] == "waiting"
        event = console.runner.confirmations.get(job_id) if console.runner else None
        if not waiting or event is None:
            raise ApiError(409, "not_waiting", f"job {job_id} is not waiting for a placement")
        event.set()
        audit("autolab_confirm_placement", str(job_id))
        return console.store.job(job_id)

    @api.get("/jobs/<int:job_id>/episodes/<int:index>/trajectory", permission=view, response=Trajectory,
             summary="Every robot's poses in an episode (map frame; metres, radians, seconds from the start)")
    def trajectory(job_id: int, index: int):
        job_or_404(job_id)
        episode = console.store.episode(job_id, index)
        if episode is None:
            raise not_found(f"episode {index} of job {job_id}")
        path = Path(episode["folder"]) / "trajectory.json"
        if not path.exists():
            raise ApiError(409, "no_trajectory", f"episode {index} of job {job_id} has no trajectory (yet)")
        return json.loads(path.read_text())

    @api.get("/lab", permission=view, response=LabState, summary="The map, every robot at its live pose, the lights")
    def lab_view():
        snapshot = console.lab.snapshot()
        running = console.store.jobs(("evaluating",), limit=1)
        return {**snapshot, "job": running[0] if running else None}

    @api.post("/lab/estop", permission=view, response=Reached, summary="E-stop every robot of the lab")
    def estop_all():
        reached = console.lab.estop_all(f"e-stop-all by {current_principal.name}")
        audit("autolab_estop_all", "lab", robots=reached)
        return {"robots": reached}

    @api.post("/lab/robots/<robot>/reset", permission=run, response=dict[str, float],
              summary="Put a simulated robot back at its start pose")
    def reset_robot(robot: str):
        link = console.lab.link(robot)
        if link is None:
            raise not_found(f"robot {robot!r}")
        if console.store.jobs(("evaluating",), limit=1):
            raise ApiError(409, "job_running", "a job is running; abort it first")
        try:
            pose = console.lab.reset(link)
        except HostError as exc:
            raise ApiError(409, "cannot_reset", str(exc)) from exc
        audit("autolab_reset", robot)
        return {k: float(pose[k]) for k in ("x", "y", "yaw")}

    return api
