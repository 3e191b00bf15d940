"""A real three-robot sim lab (one robot-agent process, one world, AIDO FIFOs per robot) and a
real dashboard serving it with real AIDO agents (.venv-aido) declared: for the API and browser
tests."""

from __future__ import annotations

import shutil
import subprocess
import threading
import time
from pathlib import Path

import requests
from helpers import PASSWORD, ROOT
from servers import BIN, LiveServer, stop_group

DATA = ROOT / "tests" / "data" / "autolab"
AIDO_PYTHON = ROOT / ".venv-aido" / "bin" / "python"
ROBOTS = ["duckiebot", "duckiebot2", "duckiebot3"]


class SimLab:
    """``robot-agent --lab 3`` with a Unix socket per robot and AIDO FIFOs in one folder."""

    def __init__(self, folder: Path, *args: str):
        folder.mkdir(parents=True, exist_ok=True)
        self.folder, self.fifos, self.token_file = folder, folder / "fifos", folder / "lab.token"
        self.addresses = [f"unix:{folder / r}.sock" for r in ROBOTS]
        self.lines: list[str] = []
        self.proc = subprocess.Popen(
            [str(BIN / "robot-agent"), "--backend", "sim", "--lab", "3", "--listen", f"unix:{folder}/{{robot}}.sock",
             "--token-file", str(self.token_file), "--aido-fifos", str(self.fifos), "--fps", "15", *args],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
        threading.Thread(target=self._read, daemon=True).start()
        deadline = time.time() + 30
        while not any("lab ready" in line for line in list(self.lines)):
            if self.proc.poll() is not None or time.time() > deadline:
                self.stop()
                raise RuntimeError("the sim lab did not start:\n" + "\n".join(self.lines))
            time.sleep(0.05)

    def _read(self):
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))

    def link(self, robot: str):
        """A link client of the test's own, to watch or change a robot."""
        from dashboard.robots.link import RobotLink

        client = RobotLink(f"unix:{self.folder / robot}.sock", self.token_file.read_text().strip(), "test")
        client.subscribe("telemetry")
        client.start()
        assert client.wait_online()
        return client

    def stop(self):
        stop_group(self.proc)
        (self.folder / "robot-agent.log").write_text("\n".join(self.lines))  # to read after a failure


def lab_toml(lab: SimLab) -> str:
    agents = DATA.parent / "aido"
    return f"""aido_fifos = "{lab.fifos}"

[agents.forward]
command = ["{AIDO_PYTHON}", "{agents / 'agent.py'}"]

[agents.straight]
command = ["{AIDO_PYTHON}", "{agents / 'agent.py'}"]
env = {{ FORWARD_AGENT_STRAIGHT = "1" }}

[agents.crashing]
command = ["{AIDO_PYTHON}", "{DATA / 'crashing_agent.py'}"]

[agents.silent]
command = ["{AIDO_PYTHON}", "{agents / 'bad_agent.py'}", "silent"]

[agents.missing]
command = ["{lab.folder / 'no-such-program'}"]
"""


class Console:
    """A dashboard serving the lab, with an operator's and a viewer's API token."""

    def __init__(self, data_dir: Path, lab: SimLab, settings: str = ""):
        self.data_dir, self.lab = data_dir, lab
        pkg = data_dir / "package-data" / "autolab"
        if not pkg.exists():
            (pkg / "experiments").mkdir(parents=True)
            for path in (DATA / "experiments").glob("*.toml"):
                shutil.copy(path, pkg / "experiments" / path.name)
            (pkg / "lab.toml").write_text(lab_toml(lab))
            (data_dir / "settings.toml").write_text("[packages.autolab]\nfirst_commands_timeout_s = 6\n" + settings)
            self.tokens = {role: self._token(role) for role in ("operator", "viewer")}
            (data_dir / "tokens").write_text(" ".join(self.tokens[r] for r in ("operator", "viewer")))
        else:
            operator, viewer = (data_dir / "tokens").read_text().split()
            self.tokens = {"operator": operator, "viewer": viewer}
        self.start()

    def _token(self, role: str) -> str:
        run = lambda *a, **kw: subprocess.run([str(BIN / "dashboard"), *a, "--data-dir", str(self.data_dir)],
                                              capture_output=True, text=True, timeout=60, check=True, **kw)
        run("users", "add", role, "--role", role, input=PASSWORD + "\n")
        return run("tokens", "create", "--user", role).stdout.strip().splitlines()[-1]

    def start(self):
        self.server = LiveServer(self.data_dir, "--robot", ",".join(self.lab.addresses),
                                 "--robot-token-file", str(self.lab.token_file))
        self.url = self.server.url

    def stop(self):
        self.server.stop()

    def api(self, method: str, path: str, role: str = "operator", **kw) -> requests.Response:
        return requests.request(method, f"{self.url}/api/autolab{path}", timeout=10,
                                headers={"Authorization": f"Bearer {self.tokens[role]}"}, **kw)

    def submit(self, experiment: str, agent: str, repetitions: int = 1) -> dict:
        resp = self.api("POST", "/jobs", json={"experiment": experiment, "agent": agent, "repetitions": repetitions})
        assert resp.status_code == 201, resp.text
        return resp.json()

    def job(self, job_id: int) -> dict:
        resp = self.api("GET", f"/jobs/{job_id}")
        assert resp.status_code == 200, resp.text
        return resp.json()

    def wait_final(self, job_id: int, timeout: float = 90) -> dict:
        deadline = time.time() + timeout
        while time.time() < deadline:
            job = self.job(job_id)
            if job["state"] not in ("queued", "evaluating"):
                return job
            time.sleep(0.2)
        raise AssertionError(f"job {job_id} did not finish: {self.job(job_id)}")
