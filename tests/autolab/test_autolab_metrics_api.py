"""A real 3-repetition job in the sim lab, then its results over REST: the metrics of every robot
per episode computed from the stored trajectories, the scores, and the repeatability tables as
JSON and CSV; anonymous requests are refused."""

from __future__ import annotations

import csv
import io
import math
import subprocess
import time

import pytest
import requests


@pytest.fixture(scope="module")
def finished(console):
    from test_autolab_recording import RERUN

    # the dashboard records episodes with rerun-sdk: no analytics from this machine's rerun
    subprocess.run([str(RERUN), "analytics", "disable"], capture_output=True, timeout=60, check=True)
    deadline = time.time() + 30  # a lab just started: its lights level comes with the robots' telemetry
    while not all(r["lights"] is not None for r in console.api("GET", "/lab").json()["robots"]):
        assert time.time() < deadline, "the robots report no lights level"
        time.sleep(0.2)
    job = console.submit("lab-long", "forward", repetitions=3)  # 8 s: time for an agent to start on a loaded machine
    done = console.wait_final(job["id"], timeout=150)
    assert done["state"] == "success", (done["reason"], [(s["step"], s["state"], s["reason"]) for s in done["steps"]])
    return done


def test_a_jobs_metrics_per_episode_and_robot(console, finished):
    resp = console.api("GET", f"/jobs/{finished['id']}/metrics", role="viewer")
    assert resp.status_code == 200, resp.text
    view = resp.json()
    assert [e["index"] for e in view["episodes"]] == [1, 2, 3]
    assert view["active"] == ["duckiebot"]
    for episode in view["episodes"]:
        assert set(episode["robot"]) == {"duckiebot", "duckiebot2", "duckiebot3"}
        ego, parked = episode["robot"]["duckiebot"], episode["robot"]["duckiebot2"]
        assert 0.5 < ego["survival_time"] < 9.0  # the episode's poses, up to its end (time or leaving the road)
        assert ego["driven_any"] > 0.1 and ego["driven_lanedir_consec"] > 0.1
        assert ego["driven_lanedir_consec"] <= ego["driven_any"] + 1e-6
        assert abs(ego["mpd"]) < 0.11 and ego["mod"] is not None  # in its lane: within half a lane
        assert set(parked) == set(ego) and parked["mpd"] is not None  # parked in its lane (its pose has noise)
    trajectory = console.api("GET", f"/jobs/{finished['id']}/episodes/1/trajectory").json()["robots"]["duckiebot"]
    driven = sum(math.hypot(b["x"] - a["x"], b["y"] - a["y"]) for a, b in zip(trajectory, trajectory[1:]))
    first = view["episodes"][0]["robot"]["duckiebot"]
    assert first["driven_any"] == pytest.approx(driven, rel=1e-3)  # a pose stored twice at one time counts once
    assert first["survival_time"] == pytest.approx(trajectory[-1]["t"] - trajectory[0]["t"], rel=1e-6)
    mpd = view["summary"]["mpd"]
    values = [e["robot"]["duckiebot"]["mpd"] for e in view["episodes"]]
    assert mpd["n"] == 3 and mpd["mean"] == pytest.approx(sum(values) / 3)
    assert mpd["std"] == pytest.approx(math.sqrt(sum((v - mpd["mean"]) ** 2 for v in values) / 2))
    assert [s["metric"] for s in view["scores"]][:2] == ["driven_lanedir_consec", "survival_time"]
    assert view["units"]["deviation-center-line"] == "m*s" and view["units"]["mpd"] == "m"
    assert console.api("GET", "/jobs/9999/metrics").status_code == 404


def test_repeatability_tables_over_jobs_as_json_and_csv(console, finished):
    job_id = finished["id"]
    table = console.api("GET", f"/compare?jobs={job_id}", role="viewer").json()
    same = table["tables"]["same_robot"]
    assert [(r["group"], r["n"]) for r in same] == [({"job": job_id, "robot": "duckiebot"}, 3)]
    assert table["tables"]["labs"][0]["group"] == {"lab": "loop"}
    assert table["ranking"] == [{"job": str(job_id), "rank": 1, "scores": table["ranking"][0]["scores"]}]
    resp = console.api("GET", f"/compare?jobs={job_id}&format=csv", role="viewer")
    assert resp.status_code == 200 and resp.headers["Content-Type"].startswith("text/csv")
    rows = list(csv.reader(io.StringIO(resp.text)))
    assert rows[1][:3] == ["same_robot", f"job={job_id} robot=duckiebot", "3"]
    assert float(rows[1][rows[0].index("mpd mean (m)")]) == pytest.approx(same[0]["metrics"]["mpd"]["mean"], rel=1e-5)
    assert console.api("GET", "/compare?jobs=9999").status_code == 404
    assert console.api("GET", "/compare?jobs=a,b").status_code == 422
    assert console.api("GET", "/compare?jobs=" + "9" * 30).status_code == 422  # no id beyond what SQLite holds


def test_anonymous_requests_to_the_results_are_refused(console, finished):
    job_id = finished["id"]
    for path in (f"/jobs/{job_id}/metrics", f"/compare?jobs={job_id}", f"/compare?jobs={job_id}&format=csv"):
        resp = requests.get(f"{console.url}/api/autolab{path}", timeout=10)
        assert resp.status_code in (401, 403), (path, resp.status_code)
        assert "mpd" not in resp.text


def test_the_report_page_shows_the_job(console, finished):
    job_id = finished["id"]
    resp = console.api("GET", f"/jobs/{job_id}/report", role="viewer")
    assert resp.status_code == 200 and resp.headers["Content-Type"].startswith("text/html")
    page = resp.text
    for part in ('id="identification"', 'id="scores"', 'id="repeatability-table"', 'class="report-map"',
                 'id="compliance"', 'id="environment"', "lab-long", "forward", "driven_lanedir_consec"):
        assert part in page, part
    assert page.count('class="report-map"') == 3
    for name in ("trajectory.csv", "trajectory.json", "aido-duckiebot.cbor", "commands.json"):
        assert f"/api/autolab/jobs/{job_id}/episodes/1/files/{name}" in page, name
    traj_csv = console.api("GET", f"/jobs/{job_id}/episodes/1/files/trajectory.csv", role="viewer")
    assert traj_csv.status_code == 200 and traj_csv.text.splitlines()[0] == "robot,t,x,y,yaw"
    poses = console.api("GET", f"/jobs/{job_id}/episodes/1/trajectory").json()["robots"]
    assert len(traj_csv.text.splitlines()) == 1 + sum(len(p) for p in poses.values())
    cbor = console.api("GET", f"/jobs/{job_id}/episodes/1/files/aido-duckiebot.cbor", role="viewer")
    folder = console.data_dir / "package-data" / "autolab" / "jobs" / str(job_id) / "episode-1"
    assert cbor.status_code == 200 and cbor.content == (folder / "aido-duckiebot.cbor").read_bytes()
    for bad in ("../../../settings.toml", "..%2Fcompliance.json", "lab.toml", "nothing.json"):
        assert console.api("GET", f"/jobs/{job_id}/episodes/1/files/{bad}").status_code == 404, bad
    assert console.api("GET", "/jobs/9999/report").status_code == 404


def test_anonymous_requests_to_the_report_and_files_are_refused(console, finished):
    job_id = finished["id"]
    for path in (f"/jobs/{job_id}/report", f"/jobs/{job_id}/episodes/1/files/trajectory.csv",
                 f"/jobs/{job_id}/episodes/1/files/aido-duckiebot.cbor"):
        resp = requests.get(f"{console.url}/api/autolab{path}", timeout=10, allow_redirects=False)
        assert resp.status_code in (401, 403), (path, resp.status_code)


def test_every_episode_has_a_recording_that_passes_rrd_verify(console, finished, tmp_path):
    from test_autolab_recording import rrd_verify

    job_id = finished["id"]
    resp = console.api("GET", f"/jobs/{job_id}/episodes/1/recording.rrd", role="viewer")
    assert resp.status_code == 200, resp.text
    path = tmp_path / "episode-1.rrd"
    path.write_bytes(resp.content)
    frames = console.api("GET", f"/jobs/{job_id}/episodes/1/files/frames.json").json()["robots"]
    assert len(resp.content) > 1000 * sum(len(f) for f in frames.values())  # every robot's JPEG frames are in it
    verified = rrd_verify(path)
    assert verified.returncode == 0, verified.stdout + verified.stderr
    assert console.api("GET", f"/jobs/{job_id}/episodes/99/recording.rrd").status_code == 404
    anonymous = requests.get(f"{console.url}/api/autolab/jobs/{job_id}/episodes/1/recording.rrd", timeout=10)
    assert anonymous.status_code in (401, 403)


def test_the_recording_viewer_is_only_for_signed_in_viewers(console, finished):
    anonymous = requests.get(f"{console.url}/autolab/viewer/", timeout=10, allow_redirects=False)
    assert anonymous.status_code in (302, 401, 403)
    assert "Rerun" not in anonymous.text
    if anonymous.status_code == 302:
        assert "/login" in anonymous.headers["Location"]
    # a viewer's token reaches the viewer's page (the rerun binary of the installed SDK, on 127.0.0.1)
    page = requests.get(f"{console.url}/autolab/viewer/", timeout=60,
                        headers={"Authorization": f"Bearer {console.tokens['viewer']}"})
    assert page.status_code == 200 and "re_viewer.js" in page.text
    wasm = requests.head(f"{console.url}/autolab/viewer/re_viewer_bg.wasm", timeout=60,
                         headers={"Authorization": f"Bearer {console.tokens['viewer']}"})
    assert wasm.status_code == 200
    assert requests.get(f"{console.url}/autolab/viewer/../settings.toml", timeout=10,
                        headers={"Authorization": f"Bearer {console.tokens['viewer']}"}).status_code == 404
