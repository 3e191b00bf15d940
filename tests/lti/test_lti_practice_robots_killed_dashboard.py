"""A killed dashboard leaves no practice robot running (a practice robot left running may keep
driving): a real dashboard (gunicorn master and worker) starts two learners' robot-agent
processes, each in a session of its own so that no signal to the dashboard's group reaches
them; the dashboard's whole group is then killed with SIGKILL, so no shutdown hook runs, and
the agents must end anyway (dashboard.api.start_child, the parent-death signal).
The orderly stop is test_lti_robots.test_practice_robots_end_with_the_dashboard."""

from __future__ import annotations

import os
import signal

import pytest
from helpers import wait_for
from test_lti_robots import Launch, _world, gone, practice_agents

pytestmark = pytest.mark.timeout(240)  # a loaded 2-core machine


def test_practice_robots_end_when_the_dashboard_is_killed(tmp_path_factory):
    world = _world(tmp_path_factory, settings="[packages.lti]\nlearner_robot_fps = 2\n")
    pids: dict[str, int] = {}
    try:
        kim, lea = Launch(world, "kim", "practice-drive"), Launch(world, "lea", "practice-drive")
        pids = practice_agents(world)
        assert set(pids) == {kim.robot, lea.robot}
        assert all(os.getsid(pid) == pid for pid in pids.values())  # out of reach of a signal to the dashboard's group

        os.killpg(world.server.proc.pid, signal.SIGKILL)
        world.server.proc.wait(timeout=20)
        assert wait_for(lambda: all(gone(pid) for pid in pids.values()), 30, 0.2), \
            f"practice robots left running after the dashboard was killed: {pids}"
    finally:
        for pid in pids.values():
            if not gone(pid):
                os.killpg(pid, signal.SIGKILL)
        world.server.stop()
        world.platform.stop()
        world.agent.stop()
