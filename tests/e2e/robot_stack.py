"""The simulated robot stack as `make run` starts it (agent + dashboard, scripts/run-dev.sh),
with users per role and a link to the agent for the test's own calls (tests only)."""

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import requests
from helpers import PASSWORD, ROOT, cli, wait_for
from servers import free_port

from dashboard.robots.link import RobotLink

ROBOT = "duckiebot"


class Stack:
    def __init__(self, data_dir: Path):
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.data_dir = data_dir
        env = {**os.environ, "BIN": str(Path(sys.executable).parent), "DATA_DIR": str(data_dir),
               "PORT": str(self.port), "ROBOT": ROBOT}
        self.proc = subprocess.Popen([str(ROOT / "scripts" / "run-dev.sh")], cwd=ROOT, env=env, text=True,
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True)
        self.lines = []
        threading.Thread(target=lambda: [self.lines.append(l) for l in self.proc.stdout], daemon=True).start()
        deadline = time.time() + 30
        while time.time() < deadline:
            try:
                if requests.get(self.url + "/healthz", timeout=1).ok:
                    break
            except (requests.ConnectionError, requests.Timeout):  # gunicorn listens before its worker answers
                time.sleep(0.1)
        for name, role in [("ada", "operator"), ("bob", "operator"), ("val", "viewer"), ("root", "admin")]:
            assert cli("users", "add", name, "--role", role, data_dir=data_dir, input=PASSWORD + "\n").returncode == 0
        self.token = cli("tokens", "create", "--user", "val", data_dir=data_dir).stdout.strip().splitlines()[-1]
        self.admin_token = cli("tokens", "create", "--user", "root", data_dir=data_dir).stdout.strip().splitlines()[-1]
        self.robot = RobotLink(f"unix:{data_dir / 'agent.sock'}", (data_dir / "agent.token").read_text().strip()).start()
        assert self.robot.wait_online(10)
        assert self.wait(lambda: self.state()["online"] and self.state()["pose"] is not None, 10)

    def state(self):
        return requests.get(f"{self.url}/api/teleop/{ROBOT}/state", timeout=5,
                            headers={"Authorization": f"Bearer {self.token}"}).json()

    def speed(self):
        return abs(self.state()["measured"]["v"])

    wait = staticmethod(wait_for)

    def stop(self):
        self.robot.stop()
        os.killpg(self.proc.pid, signal.SIGTERM)
        self.proc.wait(timeout=15)
