"""The practice robots' own rules (packages/lti/learner_robots.py), with real robot-agent
processes and no dashboard: what a dashboard that died left behind is ended at the next start
(and only that), and a folder whose socket path cannot work is said clearly."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import psutil
import pytest
from helpers import ROOT, wait_for

sys.path.insert(0, str(ROOT / "packages"))
from lti.learner_robots import LearnerRobots, StartFailed, agent_program  # noqa: E402
from lti.settings import Settings  # noqa: E402


def _service(folder: Path) -> LearnerRobots:
    return LearnerRobots(folder, Settings, attach=lambda address, token: SimpleNamespace(online=True),
                         detach=lambda robot: True, app_context=None)


def _exited() -> int:
    proc = subprocess.Popen(["true"])
    proc.wait()
    return proc.pid


def _agent(folder: Path, name: str, owner: int) -> subprocess.Popen:
    stem = folder / f"{name}-{owner}"
    sock = stem.with_suffix(".sock")
    proc = subprocess.Popen([agent_program(), "--backend", "sim", "--robot", name, "--listen", f"unix:{sock}",
                             "--token-file", str(stem.with_suffix(".token")), "--fps", "1"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    stem.with_suffix(".pid").write_text(f"{proc.pid} {owner}\n")
    assert wait_for(sock.exists, 20), "the agent did not start"
    return proc


def test_the_agents_of_a_dashboard_that_died_are_ended_at_the_next_start(tmp_path):
    folder = tmp_path / "robots"
    folder.mkdir()
    other_dashboard = subprocess.Popen(["sleep", "60"], start_new_session=True)  # a live process of the folder
    orphan = _agent(folder, "learner-0000000001", _exited())  # its dashboard is gone
    kept = _agent(folder, "learner-0000000002", other_dashboard.pid)
    try:
        assert _service(folder).sweep() == [orphan.pid]
        assert orphan.wait(10) is not None
        assert not list(folder.glob("learner-0000000001-*.sock")) and not list(folder.glob("learner-0000000001-*.pid"))
        assert kept.poll() is None and list(folder.glob("learner-0000000002-*.pid"))
    finally:
        for proc in (orphan, kept, other_dashboard):
            if proc.poll() is None:
                proc.kill()
                proc.wait(10)


def test_a_pid_file_naming_another_process_never_ends_it(tmp_path):
    folder = tmp_path / "robots"
    folder.mkdir()
    bystander = subprocess.Popen(["sleep", "60"], start_new_session=True)
    try:
        (folder / f"learner-0000000003-{_exited()}.pid").write_text(f"{bystander.pid} {_exited()}\n")
        assert _service(folder).sweep() == []
        assert bystander.poll() is None
    finally:
        bystander.kill()
        bystander.wait(10)


def test_a_socket_path_too_long_is_refused_clearly(tmp_path):
    folder = tmp_path / ("x" * 120)
    with pytest.raises(StartFailed, match="too long for a robot socket"):
        _service(folder).ensure("lti-someone")
    assert not _service(folder).running
