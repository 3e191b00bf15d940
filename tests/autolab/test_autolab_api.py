"""The Autolab console end to end over its REST API: a real dashboard, a real three-robot sim
lab, real AIDO agents under the reference wrapper."""

from __future__ import annotations

import math

import requests
from helpers import wait_for


def velocity(link) -> float | None:
    telemetry = link.latest.get("telemetry")
    return None if telemetry is None else abs(telemetry.payload["velocity"]["v"])


def test_lists_experiments_agents_and_the_schema(console):
    experiments = {e["id"]: e for e in console.api("GET", "/experiments", role="viewer").json()}
    assert {"lf-loop", "lf-passive", "lab-short", "collide"} <= set(experiments)
    passive = experiments["lf-passive"]
    assert passive["map"] == "loop" and passive["duration_s"] == 30
    assert [r["role"] for r in passive["robots"]] == ["active", "passive", "passive"]
    assert experiments["lf-loop"]["scoring"][0] == {"metric": "driven_lanedir_consec", "direction": "higher",
                                                   "tolerance": 0.62, "statistic": "median"}
    agents = {a["id"]: a for a in console.api("GET", "/agents", role="viewer").json()}
    assert agents["forward"]["kind"] == "command" and agents["forward"]["source"] == "lab"
    schema = console.api("GET", "/experiments/schema", role="viewer").json()
    assert {"id", "map", "robots", "duration_s"} <= set(schema["required"])
    openapi = requests.get(console.url + "/api/openapi.json", timeout=10).json()
    for path in ("/api/autolab/jobs", "/api/autolab/jobs/{job_id}/abort", "/api/autolab/lab",
                 "/api/autolab/jobs/{job_id}/episodes/{index}/trajectory"):
        assert path in openapi["paths"], path


def test_bad_requests_are_refused_and_create_nothing(console):
    before = len(console.api("GET", "/jobs").json())
    viewer = console.api("POST", "/jobs", role="viewer", json={"experiment": "lab-short", "agent": "forward"})
    assert viewer.status_code == 403
    unknown = console.api("POST", "/jobs", json={"experiment": "nope", "agent": "forward"})
    assert unknown.status_code == 404 and unknown.json()["error"]["code"] == "unknown_experiment"
    assert "lab-short" in unknown.json()["error"]["message"]
    agent = console.api("POST", "/jobs", json={"experiment": "lab-short", "agent": "nobody"})
    assert agent.status_code == 404 and agent.json()["error"]["code"] == "unknown_agent"
    assert console.api("POST", "/jobs", json={"experiment": "lab-short", "agent": "forward",
                                             "repetitions": 0}).status_code == 422
    assert console.api("POST", "/jobs", json={"experiment": "lab-short", "agent": "forward",
                                             "command": "rm -rf /"}).status_code == 422
    assert len(console.api("GET", "/jobs").json()) == before
    assert console.api("GET", "/jobs/9999").status_code == 404
    assert console.api("POST", "/jobs/9999/abort").status_code == 404


def test_lab_shows_the_map_and_every_robot_moving_live(console):
    assert wait_for(lambda: all(r["pose"] for r in console.api("GET", "/lab", role="viewer").json()["robots"]), 10)
    lab = console.api("GET", "/lab", role="viewer").json()
    assert lab["map"]["name"] == "loop" and lab["map"]["tiles"][1][1] == "curve_left/W"
    assert [r["name"] for r in lab["robots"]] == ["duckiebot", "duckiebot2", "duckiebot3"]
    assert all(r["online"] and r["pose"]["age_s"] < 0.5 for r in lab["robots"])
    assert lab["lights"]["level"] == 1.0


def test_a_job_runs_its_episodes_and_keeps_every_trajectory(console):
    job = console.submit("lab-short", "forward", repetitions=2)
    assert job["state"] == "queued"
    done = console.wait_final(job["id"])
    assert done["state"] == "success", done
    steps = [(s["step"], s["episode"], s["state"]) for s in done["steps"]]
    assert steps[:5] == [("queued", None, "ok"), ("assign", None, "ok"), ("compliance", None, "ok"),
                         ("environment", None, "ok"), ("init", 1, "ok")]
    assert ("validate", 2, "ok") in steps and steps[-1] == ("done", None, "ok")
    assert all(s["at"] >= done["created_at"] for s in done["steps"])
    compliance = next(s for s in done["steps"] if s["step"] == "compliance")["detail"]
    assert compliance["duckiebot"]["actuation"] == "ok" and compliance["duckiebot"]["camera_fps"] >= 5
    assert [e["index"] for e in done["episodes"]] == [1, 2]
    assert all(e["state"] == "completed" and e["termination"] for e in done["episodes"])
    for index in (1, 2):
        traj = console.api("GET", f"/jobs/{job['id']}/episodes/{index}/trajectory", role="viewer").json()
        assert traj["frame"] == "map" and traj["map"] == "loop"
        assert set(traj["robots"]) == {"duckiebot", "duckiebot2", "duckiebot3"}
        ego = traj["robots"]["duckiebot"]
        assert len(ego) >= 10 * ego[-1]["t"] * 0.9  # >= 10 Hz
        assert math.hypot(ego[0]["x"] - 1.4625, ego[0]["y"] - 0.7488) < 0.1  # placed at its initial pose
        assert math.hypot(ego[-1]["x"] - ego[0]["x"], ego[-1]["y"] - ego[0]["y"]) > 0.1  # and it drove
        parked = traj["robots"]["duckiebot2"]
        assert math.hypot(parked[-1]["x"] - parked[0]["x"], parked[-1]["y"] - parked[0]["y"]) < 0.05
    folder = console.data_dir / "package-data" / "autolab" / "jobs" / str(job["id"]) / "episode-1"
    for name in ("trajectory.json", "commands.json", "frames.json", "aido-duckiebot.cbor", "agent-duckiebot.log"):
        assert (folder / name).stat().st_size > 0, name
    assert (folder.parent / "compliance.json").exists() and (folder.parent / "environment.json").exists()


def test_an_agent_that_crashes_fails_the_job_and_the_robot_stops(console, sim_lab):
    link = sim_lab.link("duckiebot")
    try:
        job = console.submit("lab-short", "crashing", repetitions=2)
        assert wait_for(lambda: (velocity(link) or 0) > 0.05, 30)  # it drove
        done = console.wait_final(job["id"])
        assert done["state"] == "failed", done
        assert "exited with code 3" in done["reason"]
        assert done["episodes"][0]["state"] == "failed" and len(done["episodes"]) == 1
        assert wait_for(lambda: velocity(link) == 0.0, 1.0)
    finally:
        link.stop()


def test_an_agent_that_never_speaks_times_out(console):
    done = console.wait_final(console.submit("lab-short", "silent")["id"])
    assert done["state"] == "timeout", done
    assert "the agent on duckiebot sent no commands in 4 s" in done["reason"]


def test_an_agent_that_cannot_start_is_an_error(console):
    done = console.wait_final(console.submit("lab-short", "missing")["id"])
    assert done["state"] == "error", done
    assert "no-such-program" in done["reason"]


def test_a_lighting_change_mid_run_invalidates_the_episode(console, sim_lab):
    link = sim_lab.link("duckiebot")
    try:
        job = console.submit("lab-long", "forward")
        assert wait_for(lambda: any(s["step"] == "start" for s in console.job(job["id"])["steps"]), 30)
        assert wait_for(lambda: (velocity(link) or 0) > 0.05, 10)  # mid-run: the agent drives
        link.call("lights.set", {"level": 1.6})
        done = console.wait_final(job["id"])
    finally:
        link.call("lights.set", {"level": 1.0})
        link.stop()
    episode = done["episodes"][0]
    assert episode["state"] == "invalidated" and episode["termination"] == "lighting_changed"
    assert "lighting changed" in episode["reason"]
    assert done["state"] == "host-error" and "episode 1 invalidated" in done["reason"]


def test_a_collision_with_a_parked_robot_terminates_the_episode(console):
    # straight ahead: the forward agent's turn follows the frames it saw, and at its sharpest
    # (a 0.14 m radius) it can circle past the robot parked 0.12 m ahead
    done = console.wait_final(console.submit("collide", "straight")["id"])
    assert done["state"] == "success", done
    episode = done["episodes"][0]
    assert episode["termination"] == "collision", episode
    assert "duckiebot" in episode["reason"] and "duckiebot2" in episode["reason"]


def test_jobs_wait_in_order_and_abort(console):
    first = console.submit("lab-long", "forward")
    second = console.submit("lab-short", "forward")
    assert wait_for(lambda: console.job(first["id"])["state"] == "evaluating", 10)
    assert console.job(second["id"])["state"] == "queued"  # one job at a time
    aborted = console.api("POST", f"/jobs/{second['id']}/abort").json()
    assert aborted["state"] == "aborted"
    assert console.api("POST", f"/jobs/{first['id']}/abort", role="viewer").status_code == 403
    assert console.api("POST", f"/jobs/{first['id']}/abort").json()["state"] == "aborted"
    assert console.api("POST", f"/jobs/{first['id']}/abort").status_code == 409
    final = console.wait_final(first["id"])
    assert final["state"] == "aborted" and final["reason"] == "aborted by operator"
    assert console.job(second["id"])["episodes"] == []
