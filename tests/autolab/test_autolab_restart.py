"""A dashboard killed (SIGKILL) in the middle of a job: after a restart the job reads host-error
with the reason, the episodes recorded before are intact, and the robots are stopped."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import psutil
from lab_support import Console
from helpers import wait_for


def test_a_job_interrupted_by_sigkill_is_a_host_error_and_keeps_its_episodes(sim_lab, tmp_path):
    console = Console(Path(tmp_path / "console"), sim_lab)
    link = sim_lab.link("duckiebot")
    try:
        job = console.submit("lab-short", "forward", repetitions=3)
        assert wait_for(lambda: any(s["step"] == "start" and s["episode"] == 2
                                    for s in console.job(job["id"])["steps"]), 60), console.job(job["id"])
        assert wait_for(lambda: abs(link.latest["telemetry"].payload["velocity"]["v"]) > 0.05, 20), \
            console.job(job["id"])
        agents = [p for p in psutil.Process(console.server.proc.pid).children(recursive=True)]
        assert agents, "the agent runs as the dashboard's child"
        os.killpg(console.server.proc.pid, signal.SIGKILL)  # gunicorn's arbiter and its worker at once
        console.server.proc.wait(timeout=10)
        # the agent dies with the dashboard, and the robot stops
        assert wait_for(lambda: not any(p.is_running() and p.status() != psutil.STATUS_ZOMBIE for p in agents), 5)
        assert wait_for(lambda: link.latest["telemetry"].payload["velocity"]["v"] == 0.0, 2)
        console.start()
        console.api("GET", "/lab")  # a served request starts the console's runner
        assert wait_for(lambda: console.job(job["id"])["state"] == "host-error", 10)
        after = console.job(job["id"])
        assert after["reason"] == "interrupted: dashboard restarted"
        assert after["steps"][-1]["step"] == "recovered"
        first, second = after["episodes"][:2]
        assert first["state"] == "completed" and second["state"] == "host-error"
        assert second["reason"] == "interrupted: dashboard restarted"
        traj = console.api("GET", f"/jobs/{job['id']}/episodes/1/trajectory").json()
        assert len(traj["robots"]["duckiebot"]) > 20
        time.sleep(1)
        assert console.job(job["id"])["state"] == "host-error"  # nothing runs it again
        assert console.api("GET", "/lab").json()["job"] is None
    finally:
        link.stop()
        console.stop()
