"""Docker: one container per instance, through the Docker SDK. A service that listens on a Unix
socket (``listen = "unix"``) gets no network at all (its socket's folder is mounted, and the
dashboard reaches it through a bridge): one learner's container cannot reach another's, nor the
dashboard. Other services share the host's network (they bind 127.0.0.1 on their allocated
port, so nothing is exposed). The owner's workspace only as a volume, resource limits, and
labels that let a restarted dashboard find the containers it owns."""

from __future__ import annotations

import os
import time

from . import RunnerUnavailable

RETRY_S = 10.0  # after a failed connection, answer from memory for this long
# where docker.from_env() looks without DOCKER_HOST (the SDK's docker.constants.DEFAULT_UNIX_SOCKET;
# tests/unit/test_started_dashboard_imports.py checks they agree)
DEFAULT_SOCKET = "/var/run/docker.sock"

LABEL = "org.robot-dashboard"
WORKSPACE = "/workspace"
INSTANCE_DIR = "/instance"
SOCKET_DIR = "/run/rd-service"


class DockerRunner:
    name = "docker"

    def __init__(self, install_id: str, settings, log):
        self.install_id = install_id
        self._settings = settings  # callable: the current settings (they can change at runtime)
        self.log = log
        self._client = None
        self._failure: tuple[float, RunnerUnavailable] | None = None

    @property
    def settings(self):
        return self._settings()

    @property
    def client(self):
        if self._client is None:
            if self._failure and time.monotonic() - self._failure[0] < RETRY_S:
                raise self._failure[1]
            if not (self.settings.docker_url or os.environ.get("DOCKER_HOST") or os.path.exists(DEFAULT_SOCKET)):
                # no engine to ask: answered without loading the SDK (~1.6 MiB of RSS
                # that a robot without Docker would keep for nothing; issue 18)
                error = RunnerUnavailable(f"no Docker engine answers (no {DEFAULT_SOCKET}, DOCKER_HOST unset); "
                                          "install docker.io and start it, or set the IDE runner to 'local'")
                self._failure = (time.monotonic(), error)
                raise error
            try:
                import docker

                client = docker.DockerClient(base_url=self.settings.docker_url) if self.settings.docker_url \
                    else docker.from_env()
                client.ping()
            except ImportError as exc:
                raise RunnerUnavailable("the Docker SDK is missing: pip install docker") from exc
            except Exception as exc:
                error = RunnerUnavailable(f"no Docker engine answers ({exc}); install docker.io and start it, "
                                          "or set the IDE runner to 'local'")
                self._failure = (time.monotonic(), error)
                raise error from exc
            self._client, self._failure = client, None
        return self._client

    def check_image(self) -> None:
        import docker

        try:
            self.client.images.get(self.settings.docker_image)
        except docker.errors.ImageNotFound as exc:
            raise RunnerUnavailable(
                f"the image {self.settings.docker_image!r} is not on this machine; build or load it "
                "(docker build / docker load), nothing is pulled") from exc

    def _labels(self, instance) -> dict[str, str]:
        return {f"{LABEL}.install": self.install_id, f"{LABEL}.instance": instance.id,
                f"{LABEL}.service": instance.service, f"{LABEL}.owner": instance.owner or "",
                f"{LABEL}.port": str(instance.port)}

    def launch(self, instance, index: int, argv: list[str], env: dict[str, str]) -> None:
        if index > 0:  # later processes join the running container
            instance.handle.exec_run(argv, environment=env, detach=True, workdir=WORKSPACE)
            return
        self.check_image()
        volumes = {str(instance.workspace): {"bind": WORKSPACE, "mode": "rw"},
                   str(instance.instance_dir): {"bind": INSTANCE_DIR, "mode": "rw"}}
        if instance.socket_dir is not None:
            volumes[str(instance.socket_dir)] = {"bind": SOCKET_DIR, "mode": "rw"}
        if instance.package_dir:  # the declaring package's files, at the same path
            volumes[instance.package_dir] = {"bind": instance.package_dir, "mode": "ro"}
        for mount in self.settings.docker_mounts:
            host, _, rest = mount.partition(":")
            target, _, mode = rest.partition(":")
            volumes[host] = {"bind": target or host, "mode": mode or "ro"}
        instance.handle = self.client.containers.run(
            self.settings.docker_image, argv, detach=True, name=f"rd-{self.install_id}-{instance.id}",
            labels=self._labels(instance),
            network_mode="none" if instance.socket_dir is not None else "host", environment=env, volumes=volumes,
            working_dir=WORKSPACE, mem_limit=f"{self.settings.docker_memory_mb}m",
            nano_cpus=int(self.settings.docker_cpus * 1e9), pids_limit=self.settings.docker_pids,
            user=self.settings.docker_user or None)

    def alive(self, instance) -> bool:
        try:
            instance.handle.reload()
            return instance.handle.status == "running"
        except Exception:
            return False

    def stop(self, instance) -> None:
        container = instance.handle
        if container is None:
            return
        try:
            container.stop(timeout=5)
        except Exception as exc:
            self.log.warning("stopping container %s: %s", container.name, exc)
        try:
            container.remove(force=True)
        except Exception as exc:
            if "No such container" not in str(exc):
                self.log.warning("removing container %s: %s", container.name, exc)

    def logs(self, instance, tail: int) -> str:
        try:
            return instance.handle.logs(tail=tail).decode(errors="replace")
        except Exception as exc:
            return f"(no logs: {exc})"

    def owned(self):
        return self.client.containers.list(all=True, filters={"label": f"{LABEL}.install={self.install_id}"})

    def cleanup_orphans(self) -> list[str]:
        try:
            containers = self.owned()
        except RunnerUnavailable:
            return []
        cleaned = []
        for container in containers:
            container.remove(force=True)
            cleaned.append(f"container {container.name} ({container.labels.get(f'{LABEL}.service')})")
        return cleaned
