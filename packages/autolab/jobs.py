"""Jobs: the rules, in a plain service that takes a clock. A job is an experiment, an agent and a
number of repetitions; its states are the challenges' vocabulary. Every state change is written
before it is acted on, so a dashboard killed at any moment leaves a job that says what happened.
One job runs at a time per lab; the others wait in order of submission."""

from __future__ import annotations

import threading
import time
from typing import Callable

from dashboard.api import ApiError

from .store import Store

QUEUED, EVALUATING = "queued", "evaluating"
SUCCESS, FAILED, ERROR, HOST_ERROR, ABORTED, TIMEOUT = "success", "failed", "error", "host-error", "aborted", "timeout"
FINAL = (SUCCESS, FAILED, ERROR, HOST_ERROR, ABORTED, TIMEOUT)
STATES = (QUEUED, EVALUATING, *FINAL)
INTERRUPTED = "interrupted: dashboard restarted"
MAX_REPETITIONS = 100


class JobError(ApiError):
    pass


def unknown(what: str, name: str, known: list[str]) -> JobError:
    return JobError(404, f"unknown_{what}", f"no {what} {name!r}; known: {', '.join(known) or 'none'}")


class Jobs:
    def __init__(self, store: Store, experiments: Callable[[], dict], agents: Callable[[], dict],
                 clock: Callable[[], float] = time.time):
        self.store, self.clock = store, clock
        self._experiments, self._agents = experiments, agents
        self._aborts: dict[int, threading.Event] = {}
        self.wake = threading.Event()  # set when a job is queued or aborted: the runner looks
        self._lock = threading.Lock()

    # -- submitting -----------------------------------------------------------------------------
    def submit(self, experiment: str, agent: str, repetitions: int, by: str) -> dict:
        experiments, agents = self._experiments(), self._agents()
        if experiment not in experiments:
            raise unknown("experiment", experiment, sorted(experiments))
        if agent not in agents:
            raise unknown("agent", agent, sorted(agents))
        if not 1 <= repetitions <= MAX_REPETITIONS:
            raise JobError(422, "invalid_repetitions", f"repetitions must be between 1 and {MAX_REPETITIONS}")
        # the definition and the agent as they are now: a later edit does not change a queued job
        job_id = self.store.insert_job(experiment, agent, repetitions, experiments[experiment].model_dump(mode="json"),
                                       agents[agent].model_dump(mode="json"), by, self.clock(), QUEUED)
        self.store.add_step(job_id, "queued", "ok", f"submitted by {by}", self.clock())
        job = self.store.job(job_id)  # as submitted: the runner may take it at once
        self.wake.set()
        return job

    # -- running (called by the runner) ---------------------------------------------------------
    def next_job(self) -> dict | None:
        """The oldest queued job, moved to evaluating; None while another job evaluates."""
        with self._lock:
            if self.store.jobs((EVALUATING,), limit=1):
                return None
            for job in self.store.jobs((QUEUED,), limit=1):
                self._aborts[job["id"]] = threading.Event()
                if self.store.set_job_state(job["id"], EVALUATING, "", self.clock(), started=True, only_from=(QUEUED,)):
                    return self.store.job(job["id"], full=True)
        return None

    def finish(self, job_id: int, state: str, reason: str = "") -> bool:
        """Move an evaluating job to its final state (not if it was aborted meanwhile)."""
        assert state in FINAL
        done = self.store.set_job_state(job_id, state, reason, self.clock(), finished=True, only_from=(EVALUATING,))
        self._aborts.pop(job_id, None)
        return done

    def abort_requested(self, job_id: int) -> bool:
        event = self._aborts.get(job_id)
        return event is not None and event.is_set()

    def step(self, job_id: int, step: str, state: str, reason: str = "", episode: int | None = None,
             detail: dict | None = None) -> None:
        self.store.add_step(job_id, step, state, reason, self.clock(), episode, detail)

    # -- operator actions -----------------------------------------------------------------------
    def abort(self, job_id: int, by: str) -> dict:
        job = self.store.job(job_id)
        if job is None:
            raise JobError(404, "not_found", f"no job {job_id}")
        if job["state"] in FINAL:
            raise JobError(409, "job_finished", f"job {job_id} is already {job['state']}")
        reason = f"aborted by {by}"
        # written first: whatever happens next, the job reads aborted
        if self.store.set_job_state(job_id, ABORTED, reason, self.clock(), finished=True, only_from=(QUEUED, EVALUATING)):
            self.store.add_step(job_id, "aborted", "failed", reason, self.clock())
            event = self._aborts.get(job_id)
            if event is not None:
                event.set()
            self.wake.set()
        return self.store.job(job_id)

    # -- after a restart ------------------------------------------------------------------------
    def recover(self) -> list[int]:
        """Jobs this lab was evaluating when it stopped: host-error, with the episodes recorded
        so far kept (an episode that was running is marked interrupted)."""
        interrupted = []
        for job in self.store.jobs((EVALUATING,)):
            now = self.clock()
            if self.store.set_job_state(job["id"], HOST_ERROR, INTERRUPTED, now, finished=True, only_from=(EVALUATING,)):
                for episode in self.store.episodes(job["id"]):
                    if episode["state"] == "running":
                        self.store.end_episode(job["id"], episode["idx"], HOST_ERROR, None, INTERRUPTED, now)
                self.store.add_step(job["id"], "recovered", "failed", INTERRUPTED, now)
                interrupted.append(job["id"])
        return interrupted

    # -- reading --------------------------------------------------------------------------------
    def view(self, job_id: int) -> dict:
        job = self.store.job(job_id)
        if job is None:
            raise JobError(404, "not_found", f"no job {job_id}")
        episodes = [{"index": e["idx"], "state": e["state"], "termination": e["termination"], "reason": e["reason"],
                     "robots": e["robots"], "started_at": e["started_at"], "ended_at": e["ended_at"]}
                    for e in self.store.episodes(job_id)]
        return {**job, "steps": self.store.steps(job_id), "episodes": episodes}

    def list(self, limit: int = 50) -> list[dict]:
        return self.store.jobs(limit=limit)
