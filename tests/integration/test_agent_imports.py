"""A small robot's memory (issue 18 point 5): a running robot agent, simulated or ROS-backed,
has not loaded pydantic (~10 MiB with pydantic_core). The link contract (robot_link.protocol)
validates with msgspec; the dashboard, which uses pydantic for itself, is another process.

Seen from outside, as the libraries mapped into the agent's process (/proc/PID/maps) after a
link client has talked to it: the handshake, a call, a drive command and a stream, so every
decode and encode path has run. The ROS agent runs inside scripts/netns-run (needs root, as
`make test` has); its Unix socket is reachable from outside the network namespace."""

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from helpers import ROOT

from dashboard.robots.link import RobotLink

ROS_ENV = {"ROS_DOMAIN_ID": "48", "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_STATIC_PEERS": "127.0.0.1"}
BIN = Path(sys.executable).parent


def mapped_libraries(pid: int) -> set[str]:
    """The file names of the shared objects mapped into the process ``pid``."""
    lines = Path(f"/proc/{pid}/maps").read_text().splitlines()
    return {line.split()[-1] for line in lines if line.split()[-1].endswith(".so") or ".so." in line.split()[-1]}


def exercise(link: RobotLink) -> None:
    """Every kind of message a dashboard sends, and what the agent answers."""
    assert link.wait_online(30), link.last_error
    assert link.call("describe")["name"]
    seq = link.drive(0.0, 0.0)
    ack = link.wait_ack(seq, 10)
    assert ack is not None and ack.v == 0.0
    link.estop("test")
    link.clear_estop()
    assert link.wanted("telemetry", wait_s=10) is not None
    assert link.latency_ms() is None or link.latency_ms() >= 0


def assert_no_pydantic(pid: int) -> None:
    libraries = mapped_libraries(pid)
    assert any("/msgspec/" in path for path in libraries), sorted(libraries)  # the check sees a library
    assert [path for path in libraries if "pydantic" in path] == []


def test_a_running_sim_agent_has_not_loaded_pydantic(agent):
    link = agent.link()
    exercise(link)
    assert_no_pydantic(agent.proc.pid)


def test_a_running_ros_agent_has_not_loaded_pydantic(tmp_path):
    sock, token = tmp_path / "agent.sock", tmp_path / "agent.token"
    argv = [str(ROOT / "scripts" / "netns-run"), str(BIN / "robot-agent"), "--backend", "ros", "--robot", "duck",
            "--ros-profile", "duckietown", "--listen", f"unix:{sock}", "--token-file", str(token)]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True, env={**os.environ, **ROS_ENV}, cwd=ROOT)
    lines: list[str] = []
    threading.Thread(target=lambda: [lines.append(line.rstrip()) for line in proc.stdout], daemon=True).start()
    try:
        deadline = time.time() + 120
        while not any(" ready on " in line for line in list(lines)):
            assert proc.poll() is None and time.time() < deadline, "\n".join(lines[-30:])
            time.sleep(0.1)
        link = RobotLink(f"unix:{sock}", token.read_text().strip(), "imports-test")
        link.subscribe("telemetry")
        link.start()
        try:
            exercise(link)
            assert link.call("describe")["backend"] == "ros"
        finally:
            link.stop()
        assert_no_pydantic(proc.pid)  # netns-run execs: the agent keeps the process id
    finally:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
