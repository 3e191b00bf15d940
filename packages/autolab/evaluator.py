"""The challenges-server evaluator: take a job from a challenges-style server, run it in this lab
(through the serving dashboard's REST API: the lab is that process's), send heartbeats (whose
answer can say abort), and report the result with scores and artefacts. The vocabulary is in
docs/autolab.md ("Evaluator")."""

from __future__ import annotations

import hashlib
import json
import math
import statistics
import time
import urllib.error
import urllib.parse
import urllib.request
from dataclasses import dataclass

LOOPBACK = ("127.0.0.1", "localhost", "::1")


def check_server_url(url: str) -> str:
    """The evaluator sends its token with every request: over https, or http to this machine."""
    parts = urllib.parse.urlsplit(url)
    if parts.scheme == "https" or (parts.scheme == "http" and parts.hostname in LOOPBACK):
        return url
    raise ValueError(f"{url!r}: use https:// (the token must not travel in clear text); "
                     "http:// is only for a server on this machine")

FINAL = ("success", "failed", "error", "host-error", "aborted", "timeout")


@dataclass
class Answer:
    status_code: int
    body: bytes

    @property
    def ok(self) -> bool:
        return self.status_code < 400

    def json(self):
        return json.loads(self.body) if self.body else {}

    def raise_for_status(self) -> None:
        if not self.ok:
            raise RuntimeError(f"HTTP {self.status_code}: {self.body[:300]!r}")


@dataclass
class Endpoint:
    """A JSON HTTP service (the challenges server, or this dashboard with an API token)."""

    url: str
    headers: dict

    def call(self, method: str, path: str, json_body=None, data: bytes | None = None) -> Answer:
        headers = dict(self.headers)
        if json_body is not None:
            data, headers["Content-Type"] = json.dumps(json_body).encode(), "application/json"
        request = urllib.request.Request(self.url.rstrip("/") + path, data=data, method=method, headers=headers)
        try:
            with urllib.request.urlopen(request, timeout=30) as resp:
                return Answer(resp.status, resp.read())
        except urllib.error.HTTPError as exc:
            return Answer(exc.code, exc.read())


def scores(trajectories: dict[int, dict], robot: str) -> dict[str, float]:
    """Per job: the median over episodes of survival_time (s) and driven_any (m), the active
    robot's, as the challenges define them over the pose log."""
    survival, driven = [], []
    for traj in trajectories.values():
        poses = traj["robots"].get(robot) or []
        survival.append(poses[-1]["t"] if poses else 0.0)
        driven.append(sum(math.hypot(b["x"] - a["x"], b["y"] - a["y"]) for a, b in zip(poses, poses[1:])))
    if not survival:
        return {}
    return {"survival_time": statistics.median(survival), "driven_any": statistics.median(driven)}


class Evaluator:
    def __init__(self, server: Endpoint, dashboard: Endpoint, name: str, heartbeat_s: float = 2.0, log=print):
        self.server, self.dashboard, self.name = server, dashboard, name
        self.heartbeat_s, self.log = heartbeat_s, log

    def take(self) -> dict | None:
        resp = self.server.call("POST", "/api/take-submission", json_body={"evaluator": self.name})
        if resp.status_code == 204:
            return None
        resp.raise_for_status()
        job = resp.json()
        return job if job.get("job_id") is not None else None

    def run(self, taken: dict) -> dict:
        remote = taken["job_id"]
        sub = taken.get("submission") or {}
        submitted = self.dashboard.call("POST", "/api/autolab/jobs", json_body={
            "experiment": sub.get("experiment"), "agent": sub.get("agent"), "repetitions": sub.get("repetitions", 1)})
        if submitted.status_code != 201:  # the submission names what this lab does not have
            try:
                reason = submitted.json()["error"]["message"]
            except (ValueError, KeyError, TypeError):
                reason = f"the lab refused the job (HTTP {submitted.status_code})"
            return self.report(remote, {"status": "error", "reason": reason})
        job_id = submitted.json()["id"]
        self.log(f"challenges job {remote}: lab job {job_id}")
        while True:
            job = self.dashboard.call("GET", f"/api/autolab/jobs/{job_id}").json()
            if job["state"] in FINAL:
                break
            beat = self.server.call("POST", "/api/job-heartbeat", json_body={
                "job_id": remote, "evaluator": self.name, "status": job["state"],
                "steps": [f"{s['step']} {s['state']}" for s in job["steps"][-3:]]})
            if beat.ok and beat.json().get("abort"):
                self.log(f"challenges job {remote}: the server says abort")
                self.dashboard.call("POST", f"/api/autolab/jobs/{job_id}/abort")
            time.sleep(self.heartbeat_s)
        return self.report(remote, self.result(job))

    def result(self, job: dict) -> dict:
        trajectories = {}
        for episode in job["episodes"]:
            resp = self.dashboard.call("GET", f"/api/autolab/jobs/{job['id']}/episodes/{episode['index']}/trajectory")
            if resp.ok:
                trajectories[episode["index"]] = resp.json()
        active = next(iter(job["episodes"][0]["robots"].values()), None) if job["episodes"] else None
        return {"status": job["state"], "reason": job["reason"],
                "scores": scores(trajectories, active) if active else {},
                "episodes": [{k: e[k] for k in ("index", "state", "termination", "reason")} for e in job["episodes"]],
                "artefacts": {f"episode-{i}/trajectory.json": json.dumps(t).encode() for i, t in trajectories.items()}}

    def report(self, remote: int, result: dict) -> dict:
        artefacts = result.pop("artefacts", {})
        listed = []
        for name, data in artefacts.items():
            self.server.call("PUT", f"/api/artefacts/{remote}/{name}", data=data).raise_for_status()
            listed.append({"name": name, "size": len(data), "sha256": hashlib.sha256(data).hexdigest()})
        body = {"job_id": remote, "evaluator": self.name, **result, "artefacts": listed}
        self.server.call("POST", "/api/result", json_body=body).raise_for_status()
        self.log(f"challenges job {remote}: reported {result['status']}")
        return body
