"""Image agents on a real, loopback-only Docker engine: an unmodified AIDO agent in a container
without a network drives a robot of the sim lab; an image that does not exist is an error."""

from __future__ import annotations

from pathlib import Path

from helpers import ROOT
from lab_support import AIDO_PYTHON, Console

IMAGE = "rd-test/host-python:latest"  # the IDE tests' image: no programs, the host's mounted read-only


def docker_lab_toml(host: str) -> str:
    pyenv = Path(AIDO_PYTHON.resolve()).parents[2]  # the interpreter the AIDO venv is made of
    mounts = ["/usr:/usr:ro", "/etc/ld.so.cache:/etc/ld.so.cache:ro", f"{pyenv}:{pyenv}:ro",
              f"{ROOT / '.venv-aido'}:{ROOT / '.venv-aido'}:ro", f"{ROOT / 'tests/data/aido'}:/agent:ro"]
    return f"""
[agents.boxed]
image = "{IMAGE}"
command = ["{AIDO_PYTHON}", "/agent/agent.py"]
mounts = {mounts!r}

[agents.ghost]
image = "rd-test/no-such-image:1"
""".replace("'", '"')


def test_image_agents(sim_lab, docker_engine, tmp_path):
    host, client = docker_engine
    console = Console(tmp_path / "console", sim_lab, settings=f'docker_url = "{host}"\n')
    try:
        lab_file = console.data_dir / "package-data" / "autolab" / "lab.toml"
        lab_file.write_text(lab_file.read_text() + docker_lab_toml(host))
        ghost = console.wait_final(console.submit("lab-short", "ghost")["id"])
        assert ghost["state"] == "error", ghost
        assert "the image 'rd-test/no-such-image:1' is not on this machine" in ghost["reason"]
        boxed = console.wait_final(console.submit("lab-short", "boxed")["id"], timeout=120)
        assert boxed["state"] == "success", boxed
        traj = console.api("GET", f"/jobs/{boxed['id']}/episodes/1/trajectory").json()
        ego = traj["robots"]["duckiebot"]
        assert abs(ego[-1]["x"] - ego[0]["x"]) + abs(ego[-1]["y"] - ego[0]["y"]) > 0.1  # the boxed agent drove
        assert client.containers.list(all=True) == []  # removed after its episode
    finally:
        console.stop()
