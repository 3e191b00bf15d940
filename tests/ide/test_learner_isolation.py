"""Per-learner IDE instances in Docker (a real engine, loopback-only flags): each learner gets a
container of their own, with no network, CPU/memory limits and their own workspace only; one
learner cannot reach another's instance, through the dashboard or from inside their own; an
idle instance is stopped and its files are kept."""

from __future__ import annotations

from pathlib import Path

from helpers import wait_for
from ide_support import Gateway, docker_settings

LEARNER_IDE = Path(__file__).resolve().parent.parent / "data" / "ide" / "learner_ide"
LABEL = "org.robot-dashboard"


def _boxes(client) -> dict:
    return {c.labels[f"{LABEL}.owner"]: c for c in client.containers.list(
        all=True, filters={"label": f"{LABEL}.service=box"})}


def _gateway(live_server, host: str, extra: str = "") -> Gateway:
    settings = docker_settings(host) + 'docker_memory_mb = 256\ndocker_cpus = 0.5\n' + extra
    return Gateway(live_server(packages=[LEARNER_IDE], settings=settings))


def test_two_learners_each_get_their_own_container_and_cannot_reach_the_others(live_server, docker_engine):
    host, client = docker_engine
    gw = _gateway(live_server, host)
    ann, ben = gw.session("dev"), gw.session("dev2")
    for s in (ann, ben):
        assert gw.start(s, "box")["runner"] == "docker"
    boxes = _boxes(client)
    assert set(boxes) == {"dev", "dev2"}
    for box in boxes.values():
        config = box.attrs["HostConfig"]
        assert config["NetworkMode"] == "none"
        assert config["Memory"] == 256 * 1024 * 1024 and config["NanoCpus"] == 500_000_000
        workspaces = [m["Source"] for m in box.attrs["Mounts"] if m["Destination"] == "/workspace"]
        assert len(workspaces) == 1 and Path(workspaces[0]).name == box.labels[f"{LABEL}.owner"]

    # each learner's URL reaches their own instance: a file one writes, the other does not see
    wrote = ann.get(gw.url + "/ide/box/write?name=ann.txt&text=mine").json()
    assert wrote["files"] == ["ann.txt"]
    assert ben.get(gw.url + "/ide/box/").json()["files"] == []
    ann_workspace = next(m["Source"] for m in boxes["dev"].attrs["Mounts"] if m["Destination"] == "/workspace")
    assert (Path(ann_workspace) / "ann.txt").read_text() == "mine"
    # ... nor can read it by its path on the host: it is not in their container
    read = ben.get(gw.url + "/ide/box/read", params={"path": f"{ann_workspace}/ann.txt"}).json()
    assert "text" not in read and "No such file" in read["error"]

    # from inside their container, nothing on the host's loopback answers: not the other
    # learner's instance (its port on the dashboard's side), not the dashboard
    ann_port = int(boxes["dev"].labels[f"{LABEL}.port"])
    for port in (ann_port, gw.server.port):
        probe = ben.get(gw.url + f"/ide/box/connect?port={port}").json()
        assert probe["connected"] is False, probe

    # people without the IDE permission, or not logged in, reach no instance
    viewer = gw.session("val")
    assert viewer.get(gw.url + "/ide/box/").status_code == 403
    import requests

    assert requests.get(gw.url + "/ide/box/", headers={"Accept": "application/json"}, timeout=10).status_code == 401
    for s in (ann, ben):
        assert s.post(gw.url + "/api/ide/services/box/stop").json()["state"] == "stopped"
    assert _boxes(client) == {}


def test_an_idle_instance_is_stopped_and_its_files_are_kept(live_server, docker_engine):
    host, client = docker_engine
    gw = _gateway(live_server, host, extra="idle_minutes = 0.05\n")  # 3 s
    ann = gw.session("dev")
    gw.start(ann, "box")
    ann.get(gw.url + "/ide/box/write?name=kept.txt&text=still+here")
    (box,) = _boxes(client).values()
    workspace = Path(next(m["Source"] for m in box.attrs["Mounts"] if m["Destination"] == "/workspace"))
    assert wait_for(lambda: _boxes(client) == {}, 60, 0.5), "the idle container was not stopped"
    assert gw.services(ann)["box"]["state"] == "stopped"
    assert (workspace / "kept.txt").read_text() == "still here"
    # started again, it has them
    gw.start(ann, "box")
    assert "kept.txt" in ann.get(gw.url + "/ide/box/").json()["files"]
    ann.post(gw.url + "/api/ide/services/box/stop")
    assert _boxes(client) == {}
