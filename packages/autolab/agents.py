"""Agents: AIDO agents run unmodified, declared by an admin only (the lab file or the CLI; never
over HTTP, which lists them but cannot add one), and started per episode with their two AIDO
pipes pointing at a robot's AIDO endpoint on this host."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import threading
import time
from collections import deque
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from . import children

NAME = r"^[a-z][a-z0-9_-]{1,47}$"
LOG_LINES = 400


class AgentError(ValueError):
    """An agent declaration is invalid."""


class AgentUnusable(Exception):
    """The agent cannot be started as declared (no such image or program): the submission's
    fault, so the job's state is ``error``."""


class AgentSpec(BaseModel):
    model_config = ConfigDict(extra="forbid")

    name: str = Field(pattern=NAME)
    kind: Literal["docker", "command"]
    image: str | None = Field(None, min_length=1, max_length=256)
    command: list[str] | None = Field(None, min_length=1)
    env: dict[str, str] = Field(default_factory=dict)
    mounts: list[str] = Field(default_factory=list, description="docker: host:container[:ro|rw] (the lab file only)")
    source: Literal["lab", "database"] = "database"

    @field_validator("env")
    @classmethod
    def _env_names(cls, env: dict[str, str]):
        for key in env:
            if not re.match(r"^[A-Za-z_][A-Za-z0-9_]*$", key):
                raise ValueError(f"{key!r} is not an environment variable name")
            if key.startswith("AIDONODE_"):
                raise ValueError(f"{key} is set by the console")
        return env

    @field_validator("mounts")
    @classmethod
    def _mount_syntax(cls, mounts: list[str]):
        for mount in mounts:
            parts = mount.split(":")
            if len(parts) not in (2, 3) or not all(p.startswith("/") for p in parts[:2]) or \
                    (len(parts) == 3 and parts[2] not in ("ro", "rw")):
                raise ValueError(f"{mount!r}: give /host/path:/container/path[:ro|rw]")
        return mounts

    @model_validator(mode="after")
    def _one_way_to_run(self):
        if self.kind == "docker" and self.image is None:
            raise ValueError("a docker agent needs an image (and may give the container's command)")
        if self.kind == "command" and (self.command is None or self.image is not None or self.mounts):
            raise ValueError("a command agent has a command, and no image or mounts")
        return self

    def public(self) -> dict:
        return {"id": self.name, "kind": self.kind, "image": self.image, "command": self.command,
                "env": sorted(self.env), "mounts": self.mounts, "source": self.source}


def parse_env(pairs: list[str]) -> dict[str, str]:
    env = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise AgentError(f"--env {pair!r}: give KEY=VALUE")
        env[key] = value
    return env


def make_spec(**fields) -> AgentSpec:
    try:
        return AgentSpec(**fields)
    except ValidationError as exc:
        problems = "; ".join(f"{'.'.join(map(str, e['loc'])) or 'agent'}: {e['msg']}" for e in exc.errors())
        raise AgentError(problems) from None


# -- running ------------------------------------------------------------------------------------

def fifo_env(fifos: Path, robot: str, inside: Path | None = None) -> dict[str, str]:
    """The AIDO variables: the node reads ``<robot>-in`` and writes ``<robot>-out`` (made as a
    FIFO if missing: the ``fifo:`` prefix), as the challenges' experiment manager sets them."""
    base = inside or fifos
    return {"AIDONODE_DATA_IN": str(base / f"{robot}-in"), "AIDONODE_DATA_OUT": f"fifo:{base / f'{robot}-out'}"}


class Running:
    """One started agent: poll whether it still runs, read its log, stop it."""

    def __init__(self):
        self.lines: deque[str] = deque(maxlen=LOG_LINES)

    def exit_code(self) -> int | None:
        raise NotImplementedError

    def stop(self) -> None:
        raise NotImplementedError

    def log_text(self) -> str:
        return "\n".join(self.lines)


class RunningProcess(Running):
    def __init__(self, spec: AgentSpec, fifos: Path, robot: str, workdir: Path):
        super().__init__()
        env = {**os.environ, **spec.env, **fifo_env(fifos, robot)}
        env.pop("PYTHONPATH", None)  # the agent has its own environment, not the dashboard's
        try:
            # ends with the dashboard, even by SIGKILL, and not with the job's thread (children.py)
            self.proc = children.start(spec.command, cwd=workdir, env=env, stdin=subprocess.DEVNULL,
                                       stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                       errors="replace", start_new_session=True)
        except (FileNotFoundError, PermissionError, NotADirectoryError) as exc:
            raise AgentUnusable(f"cannot start {spec.command[0]!r}: {exc.strerror or exc}") from exc
        threading.Thread(target=self._read, daemon=True, name=f"agent log {robot}").start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))

    def exit_code(self) -> int | None:
        return self.proc.poll()

    def stop(self) -> None:
        """SIGKILL, at once: a process that exits slowly closes its two pipes one after the
        other, and the robot's endpoint can then take the half-closed pair for the next
        agent's session (seen with the reference wrapper on SIGTERM)."""
        if self.proc.poll() is not None:
            return
        try:
            os.killpg(self.proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        self.proc.wait(timeout=5)


class RunningContainer(Running):
    """A container on a loopback-only engine: no network, CPU and memory limits, the FIFO
    folder mounted, this user's ids (the FIFOs are the robot agent's, mode 0600)."""

    INSIDE = Path("/fifos")

    def __init__(self, spec: AgentSpec, fifos: Path, robot: str, settings, label: str):
        super().__init__()
        import docker

        try:
            self.client = docker.DockerClient(base_url=settings.docker_url) if settings.docker_url else docker.from_env()
            self.client.ping()
        except docker.errors.DockerException as exc:
            from .lab import HostError

            raise HostError(f"no Docker engine answers: {exc}") from exc
        try:
            self.client.images.get(spec.image)
        except docker.errors.ImageNotFound:
            raise AgentUnusable(f"the image {spec.image!r} is not on this machine (nothing is pulled)") from None
        volumes = {str(fifos): {"bind": str(self.INSIDE), "mode": "rw"}}
        for mount in spec.mounts:
            host, inside, *mode = mount.split(":")
            volumes[host] = {"bind": inside, "mode": mode[0] if mode else "ro"}
        self.container = self.client.containers.run(
            spec.image, spec.command, detach=True, network_mode="none",
            environment={**spec.env, **fifo_env(fifos, robot, self.INSIDE)}, volumes=volumes,
            user=f"{os.getuid()}:{os.getgid()}",
            mem_limit=f"{settings.docker_memory_mb}m", nano_cpus=int(settings.docker_cpus * 1e9), pids_limit=256,
            labels={"robot-dashboard.autolab": label})
        self._done = threading.Event()
        threading.Thread(target=self._read, daemon=True, name=f"agent log {robot}").start()

    def _read(self) -> None:
        try:
            for chunk in self.container.logs(stream=True, follow=True):
                for line in chunk.decode("utf-8", "replace").splitlines():
                    self.lines.append(line)
        except Exception:
            pass

    def exit_code(self) -> int | None:
        try:
            self.container.reload()
        except Exception:
            return -1
        if self.container.status in ("exited", "dead"):
            return int(self.container.attrs.get("State", {}).get("ExitCode", -1))
        return None

    def stop(self) -> None:
        try:  # killed at once, as a process agent is (see RunningProcess.stop)
            self.container.remove(force=True)
        except Exception:
            pass


def remove_containers(settings, label_value: str | None = None) -> int:
    """Remove the containers this lab started (after a restart: a lost run's agents)."""
    try:
        import docker

        client = docker.DockerClient(base_url=settings.docker_url) if settings.docker_url else docker.from_env()
        found = client.containers.list(all=True, filters={"label": "robot-dashboard.autolab" + (
            f"={label_value}" if label_value else "")})
    except Exception:
        return 0
    for container in found:
        try:
            container.remove(force=True)
        except Exception:
            pass
    return len(found)


def start(spec: AgentSpec, fifos: Path, robot: str, workdir: Path, settings, label: str) -> Running:
    workdir.mkdir(parents=True, exist_ok=True)
    if spec.kind == "command":
        return RunningProcess(spec, fifos, robot, workdir)
    return RunningContainer(spec, fifos, robot, settings, label)


def wait_exit(running: Running, timeout: float) -> int | None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        code = running.exit_code()
        if code is not None:
            return code
        time.sleep(0.05)
    return None
