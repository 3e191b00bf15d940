"""Start the real ``dashboard serve`` in its own process group, and stop it (tests only).

``LiveServer`` runs what ``dashboard serve`` runs by default: gunicorn (a master process and one
worker, both in the group). Pass ``"--dev"`` for Werkzeug's development server."""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import requests

BIN = Path(sys.executable).parent


def stop_group(proc: subprocess.Popen) -> None:
    """End a process started with start_new_session=True, and all its children."""
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=5)


def free_port(host: str = "127.0.0.1") -> int:
    with socket.socket() as s:
        s.bind((host, 0))
        return s.getsockname()[1]


class LiveServer:
    def __init__(self, data_dir: Path, *args: str, env: dict | None = None, host: str = "127.0.0.1"):
        self.host, self.port = host, free_port(host)
        self.url = f"http://{host}:{self.port}"
        self.data_dir = data_dir
        self.lines: list[str] = []
        cmd = [str(BIN / "dashboard"), "serve", "--data-dir", str(data_dir), "--host", host,
               "--port", str(self.port), *args]
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                     start_new_session=True, env={**os.environ, **(env or {})})
        threading.Thread(target=self._read, daemon=True).start()
        self._wait_ready()

    def _read(self):
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))

    def _wait_ready(self, timeout: float = 20):
        deadline = time.time() + timeout
        while time.time() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError("dashboard exited:\n" + "\n".join(self.lines))
            try:
                if requests.get(self.url + "/healthz", timeout=2).status_code == 200:
                    return
            except requests.RequestException:
                pass  # not listening yet, or gunicorn's worker is still building the app
            time.sleep(0.1)
        self.stop()
        raise RuntimeError("dashboard did not become ready:\n" + "\n".join(self.lines))

    @property
    def setup_url(self) -> str | None:
        for line in self.lines:
            m = re.search(r"(http://\S+/setup\?token=\S+)", line)
            if m:
                return m.group(1)
        return None

    def stop(self):
        stop_group(self.proc)


class AgentProcess:
    """A real ``robot-agent`` on a Unix socket in its own process group."""

    def __init__(self, folder: Path, *args: str, robot: str = "testbot"):
        folder.mkdir(parents=True, exist_ok=True)
        self.socket = folder / "agent.sock"
        self.token_file = folder / "agent.token"
        self.address = f"unix:{self.socket}"
        self.args = ["--backend", "sim", "--robot", robot, "--listen", self.address,
                     "--token-file", str(self.token_file), *args]
        self.lines: list[str] = []
        self.start()

    def start(self):
        self.proc = subprocess.Popen([str(BIN / "robot-agent"), *self.args], stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True, start_new_session=True)
        threading.Thread(target=self._read, args=(self.proc,), daemon=True).start()
        deadline = time.time() + 20
        while time.time() < deadline:
            if any(" ready on " in line for line in list(self.lines)):
                return
            if self.proc.poll() is not None:
                raise RuntimeError("robot-agent exited:\n" + "\n".join(self.lines))
            time.sleep(0.05)
        raise RuntimeError("robot-agent did not start:\n" + "\n".join(self.lines))

    def _read(self, proc):
        for line in proc.stdout:
            self.lines.append(line.rstrip("\n"))

    @property
    def token(self) -> str:
        return self.token_file.read_text().strip()

    def stop(self):
        stop_group(self.proc)
