"""The IDE gateway with the Docker runner, against a real engine (loopback-only flags)."""

from __future__ import annotations

import os
import signal

import pytest
from ide_support import TEST_IMAGE, assert_echoes, docker_settings
from helpers import wait_for

from servers import LiveServer

LABEL = "org.robot-dashboard"


def our_containers(client):
    return client.containers.list(all=True, filters={"label": f"{LABEL}.service"})


def test_a_service_container_is_proxied_and_removed_on_stop(gateway, docker_engine):
    host, client = docker_engine
    gw = gateway(settings=docker_settings(host))
    dev = gw.session("dev")
    svc = gw.start(dev, "echo")
    assert svc["runner"] == "docker"
    (container,) = our_containers(client)
    labels = container.labels
    assert labels[f"{LABEL}.service"] == "echo" and labels[f"{LABEL}.owner"] == "dev"
    assert container.attrs["HostConfig"]["NetworkMode"] == "host"
    assert container.attrs["HostConfig"]["Memory"] == 2048 * 1024 * 1024
    assert container.image.tags == [TEST_IMAGE]
    got = dev.get(gw.url + "/ide/echo/inside?x=2").json()
    assert got["service"] == "echo" and got["path"] == "/inside?x=2"
    ws = gw.ws(dev, "echo")
    assert_echoes(ws, 70_000)
    ws.close()
    logs = dev.get(gw.url + "/api/ide/services/echo/logs").json()["text"]
    assert "GET /inside?x=2" in logs  # the container's own output
    assert dev.post(gw.url + "/api/ide/services/echo/stop").json()["state"] == "stopped"
    assert our_containers(client) == []


def test_an_orphan_container_is_found_and_removed_after_a_restart(gateway, docker_engine):
    host, client = docker_engine
    gw = gateway(settings=docker_settings(host))
    dev = gw.session("dev")
    gw.start(dev, "echo")
    (container,) = our_containers(client)
    os.killpg(gw.server.proc.pid, signal.SIGKILL)  # the dashboard dies; its container runs on
    gw.server.proc.wait(5)
    container.reload()
    assert container.status == "running"
    restarted = LiveServer(gw.server.data_dir)
    try:
        assert wait_for(lambda: our_containers(client) == [], 20, 0.2)
        assert wait_for(lambda: "stopped a leftover IDE service" in "\n".join(restarted.lines), 5)
    finally:
        restarted.stop()


def test_a_missing_image_is_explained(gateway, docker_engine):
    host, _client = docker_engine
    gw = gateway(settings=docker_settings(host, image="rd-test/not-built:latest"))
    dev = gw.session("dev")
    resp = dev.post(gw.url + "/api/ide/services/echo/start")
    assert resp.status_code == 503
    assert "rd-test/not-built:latest" in resp.json()["error"]["message"]
    assert "nothing is pulled" in resp.json()["error"]["message"]


@pytest.mark.parametrize("runner", ["docker"])
def test_without_an_engine_the_message_says_what_to_install(gateway, runner, tmp_path):
    gw = gateway(settings=f'[packages.ide]\nrunner = "{runner}"\ndocker_url = "unix://{tmp_path}/none.sock"\n')
    dev = gw.session("dev")
    resp = dev.post(gw.url + "/api/ide/services/echo/start")
    assert resp.status_code == 503 and "install docker.io" in resp.json()["error"]["message"]
