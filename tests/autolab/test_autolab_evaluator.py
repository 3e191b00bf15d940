"""`dashboard autolab evaluate` against a small challenges-style server of ours: take a job,
heartbeats (one of which can say abort), the result with scores and artefacts."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import pytest
from helpers import ROOT
from servers import BIN

TOKEN = "evaluator-token-0123456789"


class ChallengesServer:
    """Hands out one submission; records heartbeats, artefacts and the result."""

    def __init__(self, submission: dict, abort_after_beats: int | None = None):
        self.submission, self.abort_after = submission, abort_after_beats
        self.taken, self.beats, self.artefacts, self.results = 0, [], {}, []
        server = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args):
                pass

            def _answer(self, status, body=None):
                data = json.dumps(body).encode() if body is not None else b""
                self.send_response(status)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(data)))
                self.end_headers()
                self.wfile.write(data)

            def _body(self) -> bytes:
                return self.rfile.read(int(self.headers.get("Content-Length") or 0))

            def do_POST(self):
                if self.headers.get("X-Messaging-Token") != TOKEN:
                    return self._answer(401, {"error": "bad token"})
                body = json.loads(self._body() or b"{}")
                if self.path == "/api/take-submission":
                    if server.taken:
                        return self._answer(204)
                    server.taken += 1
                    return self._answer(200, {"job_id": 77, "submission": server.submission})
                if self.path == "/api/job-heartbeat":
                    server.beats.append(body)
                    abort = server.abort_after is not None and len(server.beats) > server.abort_after
                    return self._answer(200, {"abort": abort})
                if self.path == "/api/result":
                    server.results.append(body)
                    return self._answer(200, {"ok": True})
                self._answer(404, {"error": "no such route"})

            def do_PUT(self):
                if self.headers.get("X-Messaging-Token") != TOKEN:
                    return self._answer(401, {"error": "bad token"})
                server.artefacts[self.path] = self._body()
                self._answer(200, {"ok": True})

        self.http = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.http.server_address[1]}"
        threading.Thread(target=self.http.serve_forever, daemon=True).start()

    def stop(self):
        self.http.shutdown()
        self.http.server_close()


@pytest.fixture
def evaluate(console, tmp_path):
    (tmp_path / "challenges.token").write_text(TOKEN)
    (tmp_path / "lab.token").write_text(console.tokens["operator"])

    def run(server: ChallengesServer):
        return subprocess.run([str(BIN / "dashboard"), "autolab", "evaluate", "--data-dir", str(tmp_path / "cli"),
                               "--server", server.url, "--token-file", str(tmp_path / "challenges.token"),
                               "--dashboard", console.url, "--dashboard-token-file", str(tmp_path / "lab.token"),
                               "--once"], capture_output=True, text=True, timeout=180)

    return run


def test_takes_runs_and_reports_with_scores_and_artefacts(evaluate):
    server = ChallengesServer({"experiment": "lab-short", "agent": "forward", "repetitions": 2})
    try:
        done = evaluate(server)
    finally:
        server.stop()
    assert done.returncode == 0, done.stderr
    assert server.taken == 1 and server.beats and all(b["job_id"] == 77 for b in server.beats)
    assert {b["status"] for b in server.beats} <= {"queued", "evaluating"}
    (result,) = server.results
    assert result["status"] == "success" and result["job_id"] == 77, result.get("reason")
    assert [e["state"] for e in result["episodes"]] == ["completed", "completed"]
    assert 0 < result["scores"]["survival_time"] <= 4.5 and result["scores"]["driven_any"] > 0.05
    names = {a["name"] for a in result["artefacts"]}
    assert names == {"episode-1/trajectory.json", "episode-2/trajectory.json"}
    uploaded = json.loads(server.artefacts["/api/artefacts/77/episode-1/trajectory.json"])
    assert uploaded["frame"] == "map" and "duckiebot" in uploaded["robots"]


def test_a_heartbeat_that_says_abort_aborts_the_lab_job(evaluate):
    server = ChallengesServer({"experiment": "lab-long", "agent": "forward"}, abort_after_beats=2)
    try:
        done = evaluate(server)
    finally:
        server.stop()
    assert done.returncode == 0, done.stderr
    (result,) = server.results
    assert result["status"] == "aborted" and result["reason"] == "aborted by operator"


def test_a_submission_this_lab_cannot_run_is_reported_as_an_error(evaluate):
    server = ChallengesServer({"experiment": "lf-loop", "agent": "someone-else"})
    try:
        done = evaluate(server)
    finally:
        server.stop()
    assert done.returncode == 0, done.stderr
    (result,) = server.results
    assert result["status"] == "error" and "no agent 'someone-else'" in result["reason"]


def test_an_unreachable_server_is_reported_not_a_traceback(evaluate):
    server = ChallengesServer({"experiment": "lab-short", "agent": "forward", "repetitions": 1})
    server.stop()  # its port is closed now
    done = evaluate(server)
    assert done.returncode == 1, done.stderr
    assert "evaluator:" in done.stderr and "Traceback" not in done.stderr


def test_the_token_never_goes_over_plain_http_to_another_host():
    sys.path.insert(0, str(ROOT / "packages"))
    from autolab.evaluator import check_server_url

    assert check_server_url("https://challenges.example.org") == "https://challenges.example.org"
    assert check_server_url("http://127.0.0.1:8080/") == "http://127.0.0.1:8080/"
    with pytest.raises(ValueError, match="https"):
        check_server_url("http://challenges.example.org")
