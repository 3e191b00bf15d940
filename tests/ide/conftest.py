"""Fixtures for the IDE gateway: a live dashboard with the echo services, a real Docker engine."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import tempfile
from pathlib import Path

import psutil
import pytest
from helpers import ROOT, wait_for
from ide_support import ECHO_IDE, TEST_IMAGE, Gateway, pings, rootfs_tar, unmount_below


@pytest.fixture
def gateway(live_server):
    def _start(settings: str = "", **kw):
        return Gateway(live_server(packages=[ECHO_IDE], settings=settings, **kw))

    return _start


@pytest.fixture(scope="session")
def docker_engine():
    """A real dockerd with loopback-only flags (no bridge, no iptables), and a local test image.
    Yields (DOCKER_HOST, client); at the end no container may be left and the engine stops."""
    if os.geteuid() != 0:
        pytest.skip("starting a Docker engine needs root on this machine")
    import docker

    folder = Path(tempfile.mkdtemp(prefix="rd-dockerd-"))  # short: the engine puts sockets in it
    started = subprocess.run([str(ROOT / "scripts" / "dockerd-loopback"), str(folder)], capture_output=True,
                             text=True, timeout=60)
    assert started.returncode == 0, started.stderr
    host = started.stdout.strip().splitlines()[-1]
    pid = int((folder / "dockerd.pid").read_text())
    client = docker.DockerClient(base_url=host)
    try:
        assert wait_for(lambda: pings(client), 30, 0.2), (folder / "dockerd.log").read_text()[-2000:]
        client.api.import_image_from_data(rootfs_tar(), repository=TEST_IMAGE.split(":")[0], tag="latest")
        yield host, client
        leftovers = [c.name for c in client.containers.list(all=True)]
        assert leftovers == [], f"containers left behind: {leftovers}"
    finally:
        for container in client.containers.list(all=True):
            container.remove(force=True)
        client.close()
        os.kill(pid, signal.SIGTERM)
        assert wait_for(lambda: not psutil.pid_exists(pid) or psutil.Process(pid).status() == psutil.STATUS_ZOMBIE, 30)
        unmount_below(folder)  # the engine leaves its own network namespace mounted
        shutil.rmtree(folder, ignore_errors=True)
