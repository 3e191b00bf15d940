"""The Autolab's long-lived children (a process agent, the rerun viewer) end with the dashboard,
even when it is killed with SIGKILL, and not with the thread that started them (the kernel's
parent-death signal follows the forking thread: packages/autolab/children.py). A stand-in for
the dashboard process starts the real ones (autolab.agents.RunningProcess, autolab.rerun_viewer
.Viewer with the installed rerun binary) from a short-lived thread, as a job or request does."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import psutil
import pytest
from helpers import ROOT, wait_for

sys.path.insert(0, str(ROOT / "packages"))
from autolab.agents import AgentUnusable, RunningProcess, make_spec  # noqa: E402

DASHBOARD = textwrap.dedent("""
    import sys, threading, time
    from pathlib import Path
    sys.path.insert(0, sys.argv[1])
    from autolab.agents import RunningProcess, make_spec
    from autolab.rerun_viewer import Viewer

    folder = Path(sys.argv[2])
    spec = make_spec(name="sleeper", kind="command", command=[sys.executable, "-c", "import time; time.sleep(600)"])
    viewer = Viewer(folder / "rerun-home")

    (folder / "episode").mkdir()
    failed = []

    def start():  # a job's (or a request's) thread: it ends once its children are started
        try:
            RunningProcess(spec, folder / "fifos", "bot", folder / "episode")
            viewer.ensure()
        except Exception as exc:
            failed.append(repr(exc))

    thread = threading.Thread(target=start)
    thread.start()
    thread.join()
    print(failed or "started", flush=True)
    time.sleep(600)
""")


def alive(proc: psutil.Process) -> bool:
    try:
        return proc.is_running() and proc.status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False


def test_children_outlive_their_thread_and_die_with_a_killed_dashboard(tmp_path):
    dashboard = subprocess.Popen([sys.executable, "-c", DASHBOARD, str(ROOT / "packages"), str(tmp_path)],
                                 stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    children: list[psutil.Process] = []
    try:
        said = []
        for line in dashboard.stdout:  # until it says so, or ends (its traceback then)
            said.append(line)
            if line.strip() == "started":
                break
        else:
            pytest.fail("".join(said))
        children = psutil.Process(dashboard.pid).children()
        agent = [c for c in children if "time.sleep(600)" in " ".join(c.cmdline())]
        viewer = [c for c in children if "--serve-web" in c.cmdline()]
        assert len(agent) == 1 and len(viewer) == 1, [c.cmdline() for c in children]
        for child in children:  # in sessions of their own: only the parent-death signal ends them
            assert os.getsid(child.pid) == child.pid

        time.sleep(2)  # the starting thread ended before "started": a signal of its end came at once
        assert alive(agent[0]) and alive(viewer[0]), "a child ended with the thread that started it"

        os.kill(dashboard.pid, signal.SIGKILL)
        dashboard.wait(timeout=10)
        assert wait_for(lambda: not any(alive(c) for c in children), 20), \
            [c.cmdline() for c in children if alive(c)]
    finally:
        for child in children:
            if alive(child):
                os.killpg(child.pid, signal.SIGKILL)
        if dashboard.poll() is None:
            os.killpg(dashboard.pid, signal.SIGKILL)
            dashboard.wait(timeout=10)


@pytest.mark.parametrize("command", [["no-such-agent-program"], ["./missing.sh"], ["/nonexistent/agent"]])
def test_a_missing_agent_program_is_unusable_not_started(tmp_path, command):
    spec = make_spec(name="missing", kind="command", command=command)
    with pytest.raises(AgentUnusable, match="cannot start"):
        RunningProcess(spec, tmp_path / "fifos", "bot", tmp_path)


def test_a_relative_agent_program_runs_from_the_episode_folder(tmp_path):
    (tmp_path / "agent.sh").write_text("#!/bin/sh\necho from $(pwd)\n")
    (tmp_path / "agent.sh").chmod(0o755)
    running = RunningProcess(make_spec(name="local", kind="command", command=["./agent.sh"]),
                             tmp_path / "fifos", "bot", tmp_path)
    assert running.proc.wait(timeout=20) == 0
    assert wait_for(lambda: running.log_text() == f"from {tmp_path}", 10), running.log_text()
