"""Unmodified AIDO agents (the real zuper-nodes-z6 wrapper and aido-protocols-daffy, in their own
environment, .venv-aido, made by `make test`) drive the simulated robot through the FIFOs."""

import os
import subprocess
import sys
import time
from collections import Counter

import pytest
from helpers import ROOT, wait_for
from servers import AgentProcess

from robot_agent.aido.endpoint import read_log
from robot_agent.aido.replay import replay

AIDO_PYTHON = ROOT / ".venv-aido" / "bin" / "python"
AGENTS = ROOT / "tests" / "data" / "aido"


@pytest.fixture(scope="module")
def aido_python():
    if not AIDO_PYTHON.exists():
        pytest.fail("the AIDO peers are not installed: run `make test` (it creates .venv-aido)")
    return str(AIDO_PYTHON)


def fifo_env(fifos, robot="db"):
    """The environment an AIDO agent container gets: where its two pipes are."""
    env = {**os.environ, "AIDONODE_DATA_IN": str(fifos / f"{robot}-in"),
           "AIDONODE_DATA_OUT": f"fifo:{fifos / f'{robot}-out'}"}
    env.pop("PYTHONPATH", None)
    return env


def run_agent(python, script, fifos, robot="db", *args, timeout=90):
    env = fifo_env(fifos, robot)
    return subprocess.run([python, str(AGENTS / script), *args], env=env, capture_output=True, text=True,
                          timeout=timeout, cwd=fifos)


def pose(link):
    return link.latest["telemetry"].payload["pose"]



@pytest.fixture
def aido_robot(tmp_path):
    fifos = tmp_path / "fifos"
    proc = AgentProcess(tmp_path / "agent", "--aido-fifos", str(fifos), "--aido-steps", "100",
                        "--aido-timeout", "3", robot="db")
    from dashboard.robots.link import RobotLink

    link = RobotLink(proc.address, proc.token)
    link.subscribe("telemetry")
    link.start()
    assert link.wait_online() and wait_for(lambda: "telemetry" in link.latest)
    yield proc, link, fifos
    link.stop()
    proc.stop()


def episodes(proc):
    return [line for line in proc.lines if "AIDO episode" in line]


def test_unmodified_agent_drives_the_robot_for_100_steps_and_the_log_replays(aido_python, aido_robot):
    proc, link, fifos = aido_robot
    start = link.latest["telemetry"].payload["encoders"]
    result = run_agent(aido_python, "agent.py", fifos)
    assert result.returncode == 0, result.stderr[-3000:]
    assert wait_for(lambda: episodes(proc), timeout=10)
    assert "100 steps, completed" in episodes(proc)[0]
    end = link.latest["telemetry"].payload["encoders"]
    driven = (end["axis_left_rad"] + end["axis_right_rad"] - start["axis_left_rad"] - start["axis_right_rad"]) / 2 * 0.0318
    assert driven > 0.5, driven  # about 0.2 m/s for 5 s
    assert wait_for(lambda: link.latest["telemetry"].payload["velocity"]["v"] == 0.0)  # and stopped
    logs = sorted((fifos / "logs").glob("*.cbor"))
    assert len(logs) == 1
    envelopes = read_log(logs[0])
    counts = Counter(e["topic"] for e in envelopes)
    assert counts["observations"] == 100 and counts["get_commands"] == 100 and counts["commands"] == 100
    assert all("z2" in e["compat"] for e in envelopes)
    first_obs = next(e for e in envelopes if e["topic"] == "observations")["data"]
    assert first_obs["camera"]["jpg_data"][:2] == b"\xff\xd8" and first_obs["odometry"]["timestamp"] > 0
    # replay the log into a fresh run of the same agent: it answers exactly the same commands
    replayer = subprocess.Popen([aido_python, str(AGENTS / "agent.py")], cwd=fifos, stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL, env=fifo_env(fifos, "rp"))
    try:
        outcome = replay(logs[0], fifos, "rp")
    finally:
        replayer.wait(timeout=30)
    assert len(outcome["replayed"]) == 100 and outcome["same"]


def test_misbehaving_agents_stop_the_robot_and_the_next_agent_is_served(aido_python, aido_robot):
    proc, link, fifos = aido_robot
    for mode, symptom, timeout in (("garbage", "protocol violation", 15), ("silent", "did not answer in time", 25)):
        bad = subprocess.Popen([sys.executable, str(AGENTS / "bad_agent.py"), mode], cwd=fifos, env=fifo_env(fifos))
        try:
            assert wait_for(lambda: any(symptom in l for l in proc.lines), timeout=timeout), mode
        finally:
            bad.kill()
            bad.wait()
    run_agent(aido_python, "aborting_agent.py", fifos)
    text = "\n".join(proc.lines)
    assert "the agent aborted" in text and "the learner's code has a bug" in text
    assert link.latest["telemetry"].payload["velocity"]["v"] == 0.0
    assert proc.proc.poll() is None  # the agent process is fine
    good = run_agent(aido_python, "agent.py", fifos)
    assert good.returncode == 0
    assert wait_for(lambda: any("100 steps, completed" in l for l in episodes(proc)), timeout=10)


def test_malformed_and_oversized_agent_messages_end_the_episode_cleanly(aido_python, aido_robot):
    """A ``compat`` that is a number is not a z2 message (dropped, no traceback); a message
    larger than MAX_ITEM is refused before it is read into memory."""
    import psutil

    from robot_agent.aido.wire import MAX_ITEM

    proc, link, fifos = aido_robot
    agent_process = psutil.Process(proc.proc.pid)
    rss_before = agent_process.memory_info().rss
    for mode, symptom in (("int-compat", "no commands in answer to get_commands"), ("huge", f"larger than {MAX_ITEM}")):
        bad = subprocess.Popen([sys.executable, str(AGENTS / "bad_agent.py"), mode], cwd=fifos, env=fifo_env(fifos))
        try:
            assert wait_for(lambda: any(symptom in l for l in proc.lines), timeout=15), (mode, proc.lines[-5:])
        finally:
            bad.kill()
            bad.wait()
    assert agent_process.memory_info().rss - rss_before < 50 * 2**20
    assert not any("Traceback" in l or "failed" in l for l in proc.lines), proc.lines
    assert link.latest["telemetry"].payload["velocity"]["v"] == 0.0
    good = run_agent(aido_python, "agent.py", fifos)
    assert good.returncode == 0
    assert wait_for(lambda: any("100 steps, completed" in l for l in episodes(proc)), timeout=10)


def test_an_agent_started_while_the_last_one_still_holds_its_pipes_gets_a_session_of_its_own(aido_python, aido_robot):
    """The ended session's leftovers never reach the next agent: a stalled agent is stuck in its
    episode, holding both pipes, with an observation it never read; the next agent, started
    right then (no settle time), is served from its first message in a fresh pair of FIFOs."""
    proc, link, fifos = aido_robot
    stuck = subprocess.Popen([sys.executable, str(AGENTS / "bad_agent.py"), "stalled"], cwd=fifos, env=fifo_env(fifos))
    try:
        first_log = fifos / "logs" / "db-s1-e1.cbor"

        def observation_sent():
            try:
                return any(e.get("topic") == "observations" for e in read_log(first_log))
            except Exception:  # not written yet, or a half-written envelope
                return False

        assert wait_for(observation_sent, timeout=20), proc.lines[-5:]
        good = run_agent(aido_python, "agent.py", fifos)
        assert good.returncode == 0, good.stderr[-3000:]
        assert wait_for(lambda: any("db-s2-e1: 100 steps, completed" in l for l in episodes(proc)), timeout=10), \
            proc.lines[-10:]
        topics = [e["topic"] for e in read_log(fifos / "logs" / "db-s2-e1.cbor")]
        assert topics[0] == "episode_start" and topics.count("commands") == 100
    finally:
        stuck.kill()
        stuck.wait()
    assert "the agent did not answer in time" in "\n".join(proc.lines)


@pytest.mark.parametrize("signal_name", ["SIGTERM", "SIGKILL"])
def test_an_agent_stopped_mid_episode_and_the_next_started_at_once(aido_python, aido_robot, signal_name):
    """As the Autolab console does between episodes: the unmodified agent is stopped during its
    episode, the next one starts right away (no settle time) and runs its whole episode."""
    import signal

    proc, link, fifos = aido_robot
    first = subprocess.Popen([aido_python, str(AGENTS / "agent.py")], cwd=fifos, env=fifo_env(fifos),
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        assert wait_for(lambda: (fifos / "logs" / "db-s1-e1.cbor").exists(), timeout=30), proc.lines[-5:]
        time.sleep(1.0)  # well into the episode
    finally:
        first.send_signal(getattr(signal, signal_name))
        first.wait(timeout=10)
    good = run_agent(aido_python, "agent.py", fifos)
    assert good.returncode == 0, good.stderr[-3000:]
    assert wait_for(lambda: any("db-s2-e1: 100 steps, completed" in l for l in episodes(proc)), timeout=10), \
        proc.lines[-10:]
    assert "db-s1-e1: 100 steps" not in "\n".join(episodes(proc))  # the first one was cut short
