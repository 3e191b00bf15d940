"""Running instances of declared services: start (in the background, with readiness checks),
stop, idle shutdown, the instance limit, and cleanup of what an earlier run left behind.

States: ``stopped`` (no instance), ``starting``, ``ready``, ``failed`` (with the reason)."""

from __future__ import annotations

import http.client
import re
import secrets
import shutil
import socket
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .bridge import SocketBridge
from .runners import RunnerUnavailable
from .runners.docker import INSTANCE_DIR, SOCKET_DIR, WORKSPACE
from .services import ServiceSpec, locate, missing

STARTING, READY, FAILED = "starting", "ready", "failed"
REAP_INTERVAL_S = 2.0
SOCKET_NAME = "service.sock"
IDE_DIR = Path(__file__).resolve().parent  # {ide_dir}: this package's helpers (desktop/session.py)


class StartRefused(Exception):
    """The service cannot start now; the message tells the user why and what to do."""

    def __init__(self, message: str, status: int = 409):
        super().__init__(message)
        self.status = status


@dataclass
class Instance:
    id: str
    service: str
    owner: str | None  # None for shared services
    runner: str
    workspace: Path
    instance_dir: Path
    port: int
    ports: dict[str, int]
    display: int | None
    package_dir: str = ""
    state: str = STARTING
    error: str | None = None
    started_at: float = field(default_factory=time.time)
    ready_at: float | None = None
    last_activity: float = field(default_factory=time.monotonic)
    connections: int = 0  # open proxied WebSockets keep an instance busy
    handle: Any = None  # what the runner needs to stop it
    socket_dir: Path | None = None  # listen = "unix": the folder of the service's socket (short: a path limit)
    bridge: SocketBridge | None = None  # listen = "unix": 127.0.0.1:port -> the socket

    @property
    def key(self) -> tuple[str, str | None]:
        return (self.service, self.owner)

    def touch(self) -> None:
        self.last_activity = time.monotonic()

    def idle_s(self) -> float:
        return 0.0 if self.connections else time.monotonic() - self.last_activity


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def free_display() -> int:
    for n in range(20, 100):
        if not Path(f"/tmp/.X{n}-lock").exists() and not Path(f"/tmp/.X11-unix/X{n}").exists():
            return n
    raise StartRefused("no free X display number (20-99)")


def safe_name(owner: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]", "_", owner)[:64] or "_"


class Manager:
    def __init__(self, specs: dict[str, ServiceSpec], settings, runners: dict[str, Any], data_dir: Path, log):
        self.specs = specs
        self._settings = settings  # callable: the package's current settings
        self.runners = runners
        self.data_dir = data_dir
        self.log = log
        self._instances: dict[tuple[str, str | None], Instance] = {}
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._reaper: threading.Thread | None = None
        self.base_paths: dict[str, str] = {}  # service id -> proxy prefix (from url_for, by the hooks)

    @property
    def settings(self):
        return self._settings()

    # -- lookup --------------------------------------------------------------------------
    def owner_key(self, spec: ServiceSpec, user: str) -> tuple[str, str | None]:
        return (spec.id, user if spec.scope == "user" else None)

    def get(self, spec: ServiceSpec, user: str) -> Instance | None:
        with self._lock:
            return self._instances.get(self.owner_key(spec, user))

    def all(self) -> list[Instance]:
        with self._lock:
            return list(self._instances.values())

    def placement(self, spec: ServiceSpec) -> tuple[str, list[str]]:
        """Where the service would run (``local`` or ``docker``) and why it cannot start there
        (empty when it can, else with what to install). Asks the Docker engine at most once."""
        choice = self.settings.runner
        if choice != "local" and spec.docker:  # services with docker = false need the host (X tools)
            try:
                self.runners["docker"].check_image()
                return "docker", []
            except RunnerUnavailable as exc:
                if choice == "docker":
                    return "docker", [str(exc)]
        return "local", [f"{r.program} is not installed: {r.hint}".rstrip(": ")
                         for r in missing(spec, self.settings.programs)]

    # -- start / stop --------------------------------------------------------------------
    def start(self, spec: ServiceSpec, user: str) -> Instance:
        runner, problems = self.placement(spec)
        if problems:
            raise StartRefused("; ".join(problems), status=503)
        with self._lock:
            key = self.owner_key(spec, user)
            current = self._instances.get(key)
            if current is not None and current.state in (STARTING, READY):
                return current
            if current is not None:  # failed: clear it before starting again
                self._discard(current)
            running = [i for i in self._instances.values() if i.state in (STARTING, READY)]
            if len(running) >= self.settings.max_instances:
                raise StartRefused(f"{len(running)} IDE services already run (the limit is "
                                   f"{self.settings.max_instances}); stop one first", status=429)
            instance = self._new_instance(spec, key, runner)
            self._instances[key] = instance
            if self._reaper is None:
                self.start_reaper()  # idle shutdown and exit detection, once something runs
        threading.Thread(target=self._launch, args=(spec, instance), name=f"ide-start-{instance.id}",
                         daemon=True).start()
        return instance

    def stop(self, spec: ServiceSpec, user: str) -> bool:
        with self._lock:
            instance = self._instances.pop(self.owner_key(spec, user), None)
        if instance is None:
            return False
        self._halt(instance)
        return True

    def _new_instance(self, spec: ServiceSpec, key, runner: str) -> Instance:
        owner = key[1]
        instance_id = f"{spec.id}-{secrets.token_hex(4)}"
        if spec.workspaces == "package":  # package data folders are <data_dir>/package-data/<id>/ (docs/packages.md)
            workspace = self.data_dir.parent / spec.package_id / "workspaces"
        else:
            workspace = Path(self.settings.workspace_root or self.data_dir / "workspaces").expanduser()
        workspace = workspace / (safe_name(owner) if owner else "shared")
        workspace.mkdir(parents=True, exist_ok=True)
        instance_dir = self.data_dir / "instances" / instance_id
        instance_dir.mkdir(parents=True, exist_ok=True)
        instance = Instance(id=instance_id, service=spec.id, owner=owner, runner=runner,
                            workspace=workspace, instance_dir=instance_dir, port=free_port(),
                            ports={name: free_port() for name in spec.ports},
                            display=free_display() if spec.display else None, package_dir=spec.package_dir)
        if spec.listen == "unix":
            # a socket path has at most 108 bytes: its own short private folder (mode 0700)
            instance.socket_dir = Path(tempfile.mkdtemp(prefix=f"rd-ide-{instance_id}-"))
            instance.bridge = SocketBridge(instance.port, instance.socket_dir / SOCKET_NAME, instance_id)
        return instance

    def _context(self, spec: ServiceSpec, instance: Instance, base_path: str = "") -> dict:
        inside = instance.runner == "docker"
        programs = {r.program: (r.program if inside else locate(r.program, self.settings.programs) or r.program)
                    for r in spec.requires}
        socket_dir = SOCKET_DIR if inside else str(instance.socket_dir)
        return {"port": instance.port, "ports": instance.ports, "display": instance.display,
                "socket": f"{socket_dir}/{SOCKET_NAME}" if instance.socket_dir else "",
                "workspace": WORKSPACE if inside else str(instance.workspace),
                "instance_dir": INSTANCE_DIR if inside else str(instance.instance_dir),
                "package_dir": spec.package_dir, "ide_dir": str(IDE_DIR), "bin": programs,
                "base_path": base_path or f"/ide/{spec.id}/"}

    def _launch(self, spec: ServiceSpec, instance: Instance) -> None:
        runner = self.runners[instance.runner]
        ctx = self._context(spec, instance, self.base_paths.get(spec.id, ""))
        deadline = time.monotonic() + spec.start_timeout_s
        try:
            for index, proc in enumerate(spec.processes):
                argv = [arg.format(**ctx) for arg in proc.argv]
                env = {k: v.format(**ctx) for k, v in proc.env.items()}
                if instance.display is not None:
                    env.setdefault("DISPLAY", f":{instance.display}")
                runner.launch(instance, index, argv, env)
                if proc.ready is not None:
                    ready = proc.ready
                    if ready.http:
                        ready = ready.model_copy(update={"http": ready.http.format(**ctx)})
                    self._wait_ready(runner, instance, ready, deadline)
            if instance.state == STARTING:
                instance.state, instance.ready_at = READY, time.time()
                instance.touch()
                self.log.info("IDE service %s ready for %s (%s)", spec.id, instance.owner or "everyone", instance.runner)
        except Exception as exc:
            self.log.warning("IDE service %s failed to start: %s", spec.id, exc)
            self._fail(instance, str(exc) or exc.__class__.__name__)

    def _wait_ready(self, runner, instance: Instance, ready, deadline: float) -> None:
        while True:
            if instance.state != STARTING:
                raise RuntimeError("stopped while starting")
            if self._is_ready(instance, ready):
                return
            if not runner.alive(instance):
                tail = runner.logs(instance, 5).strip().splitlines()
                raise RuntimeError("exited while starting" + (f": {tail[-1]}" if tail else ""))
            if time.monotonic() > deadline:
                raise RuntimeError("not ready in time; see the logs")
            time.sleep(0.1)

    @staticmethod
    def _is_ready(instance: Instance, ready) -> bool:
        if ready.x11:
            return Path(f"/tmp/.X11-unix/X{instance.display}").exists()
        port = instance.ports[ready.tcp] if ready.tcp else instance.port
        try:
            if ready.tcp:
                with socket.create_connection(("127.0.0.1", port), timeout=0.5):
                    return True
            conn = http.client.HTTPConnection("127.0.0.1", port, timeout=2)
            conn.request("GET", ready.http)
            ok = conn.getresponse().status < 500
            conn.close()
            return ok
        except OSError:
            return False

    def _fail(self, instance: Instance, reason: str) -> None:
        instance.state, instance.error = FAILED, reason
        self.runners[instance.runner].stop(instance)

    def _halt(self, instance: Instance) -> None:
        instance.state = "stopping"
        try:
            self.runners[instance.runner].stop(instance)
        finally:
            self._discard(instance, stopped=True)

    def _discard(self, instance: Instance, stopped: bool = False) -> None:
        with self._lock:
            if self._instances.get(instance.key) is instance:
                del self._instances[instance.key]
        if not stopped:
            self.runners[instance.runner].stop(instance)
        if instance.bridge is not None:
            instance.bridge.close()
        shutil.rmtree(instance.instance_dir, ignore_errors=True)
        if instance.socket_dir is not None:
            shutil.rmtree(instance.socket_dir, ignore_errors=True)

    def logs(self, instance: Instance, tail: int = 200) -> str:
        return self.runners[instance.runner].logs(instance, tail)

    # -- lifecycle -----------------------------------------------------------------------
    def cleanup_orphans(self) -> list[str]:
        cleaned = []
        for runner in self.runners.values():
            try:
                cleaned += runner.cleanup_orphans()
            except Exception as exc:
                self.log.warning("orphan cleanup (%s) failed: %s", runner.name, exc)
        for item in cleaned:
            self.log.warning("stopped a leftover IDE service from an earlier run: %s", item)
        leftover = self.data_dir / "instances"
        if leftover.exists():
            shutil.rmtree(leftover, ignore_errors=True)
        return cleaned

    def reap_once(self) -> None:
        """Stop idle instances; mark ones whose process ended as failed."""
        for instance in self.all():
            spec = self.specs.get(instance.service)
            idle_limit = min(spec.idle_minutes if spec else 30, self.settings.idle_minutes) * 60
            if instance.state == READY and not self.runners[instance.runner].alive(instance):
                tail = self.logs(instance, 3).strip().splitlines()
                self._fail(instance, "the service exited" + (f": {tail[-1]}" if tail else ""))
            elif instance.state == READY and instance.idle_s() > idle_limit:
                self.log.info("stopping idle IDE service %s of %s", instance.service, instance.owner or "everyone")
                with self._lock:
                    self._instances.pop(instance.key, None)
                self._halt(instance)

    def start_reaper(self) -> None:
        def loop():
            while not self._stop.wait(REAP_INTERVAL_S):
                try:
                    self.reap_once()
                except Exception:
                    self.log.exception("IDE reaper")

        self._reaper = threading.Thread(target=loop, name="ide-reaper", daemon=True)
        self._reaper.start()

    def shutdown(self) -> None:
        self._stop.set()
        for instance in self.all():
            self._halt(instance)
