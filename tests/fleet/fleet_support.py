"""Twenty real sim robots on one real dashboard: `robot-agent --lab 19` (one process, one world)
and one robot of its own (`AgentProcess`, so a test can kill it alone), all on one token, with
cameras at 2 fps to spare a loaded 2-core machine; users per role and a role without the fleet."""

from __future__ import annotations

import subprocess
import threading
import time
from pathlib import Path

import requests
from helpers import PASSWORD, cli
from servers import BIN, AgentProcess, LiveServer, stop_group

MAP = Path(__file__).resolve().parent / "long_loop.yaml"  # room for twenty robots
LAB_SIZE = 19
LAB = ["fleetbot"] + [f"fleetbot{i}" for i in range(2, LAB_SIZE + 1)]
LONER = "loner"
ROBOTS = sorted(LAB + [LONER])
GENEROUS_S = 60  # everything on a loaded 2-core machine gets this long


class Fleet:
    def __init__(self, folder: Path):
        folder.mkdir(parents=True, exist_ok=True)
        self.folder = folder
        self.loner = AgentProcess(folder / "loner", "--fps", "2", robot=LONER)  # makes the shared token
        self.token_file = self.loner.token_file
        self.lab_lines: list[str] = []
        self.lab = subprocess.Popen(
            [str(BIN / "robot-agent"), "--backend", "sim", "--lab", str(LAB_SIZE), "--robot", "fleetbot",
             "--listen", f"unix:{folder}/{{robot}}.sock", "--token-file", str(self.token_file), "--fps", "2", "--map", str(MAP)],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
        threading.Thread(target=lambda: [self.lab_lines.append(l.rstrip()) for l in self.lab.stdout], daemon=True).start()
        self.server = None
        try:
            deadline = time.time() + GENEROUS_S
            while not any("lab ready" in line for line in list(self.lab_lines)):
                if self.lab.poll() is not None or time.time() > deadline:
                    raise RuntimeError("the sim lab did not start:\n" + "\n".join(self.lab_lines))
                time.sleep(0.1)
            addresses = [f"unix:{folder / name}.sock" for name in LAB] + [self.loner.address]
            self.server = LiveServer(folder / "data", "--robot", ",".join(addresses),
                                     "--robot-token-file", str(self.token_file))
            self.url = self.server.url
            for name, role in [("val", "viewer"), ("ops", "operator"), ("root", "admin")]:
                assert cli("users", "add", name, "--role", role, data_dir=self.server.data_dir,
                           input=PASSWORD + "\n").returncode == 0
            self.tokens = {name: self.token_for(name) for name in ("val", "ops", "root")}
            # a role that may see the fleet and nothing else, and one that may not even that
            for role, permissions in [("fleetonly", ["fleet.view"]), ("guest", [])]:
                self.admin("POST", "/api/core/roles", {"name": role}).raise_for_status()
                self.admin("PUT", f"/api/core/roles/{role}/permissions", {"permissions": permissions}).raise_for_status()
            for name in ("fleetonly", "guest"):
                assert cli("users", "add", name, "--role", name, data_dir=self.server.data_dir,
                           input=PASSWORD + "\n").returncode == 0
                self.tokens[name] = self.token_for(name)
        except BaseException:
            self.stop()
            raise

    def token_for(self, user: str) -> str:
        done = cli("tokens", "create", "--user", user, data_dir=self.server.data_dir)
        assert done.returncode == 0, done.stderr
        return done.stdout.strip().splitlines()[-1]

    def admin(self, method: str, path: str, body=None):
        return requests.request(method, self.url + path, json=body, timeout=30,
                                headers={"Authorization": f"Bearer {self.tokens['root']}"})

    def snapshot(self, user: str = "val") -> dict:
        resp = requests.get(self.url + "/api/fleet/robots", timeout=30,
                            headers={"Authorization": f"Bearer {self.tokens[user]}"})
        resp.raise_for_status()
        return resp.json()

    def robots(self, user: str = "val") -> dict[str, dict]:
        return {r["name"]: r for r in self.snapshot(user)["robots"]}

    def wait_until(self, predicate, what: str, timeout: float = GENEROUS_S) -> dict:
        """Poll the snapshot until ``predicate(robots by name)`` holds; the last robots otherwise."""
        deadline, robots = time.time() + timeout, {}
        while time.time() < deadline:
            try:
                robots = self.robots()
                if predicate(robots):
                    return robots
            except requests.RequestException:
                pass
            time.sleep(0.25)
        raise AssertionError(f"not within {timeout} s: {what}; last seen: "
                             + str({n: (r["state"], r["estop"]) for n, r in robots.items()}))

    def link(self, robot: str):
        """A link client of the test's own, to e-stop a robot as its physical button would."""
        from dashboard.robots.link import RobotLink

        address = self.loner.address if robot == LONER else f"unix:{self.folder / robot}.sock"
        client = RobotLink(address, self.token_file.read_text().strip(), "test").start()
        assert client.wait_online(30)
        return client

    def stop(self):
        if self.server is not None:
            self.server.stop()
        stop_group(self.lab)
        self.loner.stop()
