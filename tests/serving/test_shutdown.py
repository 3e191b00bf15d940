"""SIGTERM on a dashboard whose robot is being driven (what `docker stop` and systemd send):
the robot links are closed before anything else, the operator's session is ended, and the
process exits cleanly within the graceful timeout. The robot's output is read from the agent
itself by a link of the test's own."""

from __future__ import annotations

import itertools
import json
import os
import signal
import socket
import threading
import time

import psutil
import pytest
import websocket
from helpers import PASSWORD, cli, wait_for
from servers import AgentProcess, LiveServer

from dashboard.robots.link import RobotLink

ROBOT = "testbot"
GRACEFUL_S = 8


class Driver:
    """A hand-driven Socket.IO client of /teleop, as the Drive page: acquire, then drive."""

    def __init__(self, server, token: str):
        url = server.url.replace("http://", "ws://") + "/socket.io/?EIO=4&transport=websocket"
        self.ws = websocket.create_connection(url, timeout=10)
        assert self.ws.recv().startswith("0{")
        self.ws.send("40/teleop," + json.dumps({"token": token}))
        assert self.ws.recv().startswith("40/teleop,{")
        self.replies: dict[int, dict] = {}
        self.closed_at: float | None = None  # when the server ended the connection
        self.ids = itertools.count(1)
        self.lock = threading.Lock()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        while True:
            try:
                msg = self.ws.recv()
            except Exception:
                msg = ""
            if not msg:
                self.closed_at = time.monotonic()
                return
            if msg == "2":
                self.send("3")
            elif isinstance(msg, str) and msg.startswith("43/teleop,"):
                body = msg[len("43/teleop,"):]
                self.replies[int(body[:body.index("[")])] = json.loads(body[body.index("["):])[0]

    def send(self, text: str) -> None:
        with self.lock:
            self.ws.send(text)

    def call(self, event: str, data: dict, wait: bool = True) -> dict | None:
        ack_id = next(self.ids)
        self.send(f"42/teleop,{ack_id}" + json.dumps([event, data]))
        if not wait:
            return None
        assert wait_for(lambda: ack_id in self.replies, 5), (event, "no reply")
        return self.replies[ack_id]


@pytest.fixture
def stack(tmp_path):
    agent = AgentProcess(tmp_path / "agent", robot=ROBOT)
    data_dir = tmp_path / "dashboard"
    server = LiveServer(data_dir, "--robot", agent.address, "--robot-token-file", str(agent.token_file),
                        "--graceful-timeout", str(GRACEFUL_S))
    monitor = RobotLink(agent.address, agent.token, client_name="test-monitor").start()
    yield agent, server, monitor
    monitor.stop()
    server.stop()
    agent.stop()


def send_sigterm(server, how: str) -> None:
    if how == "master":  # as docker stop and systemd do
        os.kill(server.proc.pid, signal.SIGTERM)
    elif how == "group":  # as `kill -- -PGID` does: the worker gets it from the group and again from the master
        os.killpg(server.proc.pid, signal.SIGTERM)
    else:  # the worker's handler is still stopping the robots when the second one comes
        worker = psutil.Process(server.proc.pid).children()[0].pid
        os.kill(worker, signal.SIGTERM)
        time.sleep(0.005)
        os.kill(worker, signal.SIGTERM)
        os.kill(server.proc.pid, signal.SIGTERM)


@pytest.mark.parametrize("how", ["master", "group", "worker twice"])
def test_sigterm_stops_the_robot_first_and_exits_cleanly_within_the_graceful_timeout(stack, how):
    agent, server, monitor = stack
    assert monitor.wait_online(10)
    assert cli("users", "add", "ada", "--role", "operator", data_dir=server.data_dir, input=PASSWORD + "\n").returncode == 0
    token = cli("tokens", "create", "--user", "ada", data_dir=server.data_dir).stdout.strip().splitlines()[-1]

    def output() -> float:
        return monitor.call("state", timeout=2)["safety"]["output"]["v"]

    driver = Driver(server, token)
    assert driver.call("acquire", {"robot": ROBOT})["ok"]
    seq = itertools.count(1)
    deadline = time.monotonic() + 15
    while output() <= 0.15:  # the first commands are held until the dashboard sees the camera
        assert driver.call("drive", {"robot": ROBOT, "v": 0.2, "omega": 0.0, "seq": next(seq)})["ok"]
        assert time.monotonic() < deadline, "the robot did not move"
        time.sleep(0.05)

    driving = threading.Event()
    driving.set()

    def keep_driving():  # the operator goes on driving at 20 Hz through the shutdown
        while driving.is_set() and driver.closed_at is None:
            try:
                driver.call("drive", {"robot": ROBOT, "v": 0.2, "omega": 0.0, "seq": next(seq)}, wait=False)
            except Exception:
                return
            time.sleep(0.05)

    threading.Thread(target=keep_driving, daemon=True).start()
    time.sleep(0.3)
    assert output() > 0.15
    sent_at = time.monotonic()
    send_sigterm(server, how)

    assert wait_for(lambda: output() == 0.0, 2.0, 0.02), "the robot still moves"
    stopped_after = time.monotonic() - sent_at
    rc = server.proc.wait(timeout=GRACEFUL_S + 5)
    exited_after = time.monotonic() - sent_at
    driving.clear()
    print(f"robot stopped {stopped_after:.3f} s, process exited {exited_after:.2f} s after SIGTERM")
    log = list(server.lines)
    assert rc == 0, "\n".join(log)
    assert stopped_after < 1.0, stopped_after
    # a client closing at SIGTERM once held the worker to its graceful timeout (8.09 s): engine.io's
    # disconnect waited on it forever (dashboard/server.py bounds it now)
    assert exited_after < GRACEFUL_S, (exited_after, "\n".join(log))
    assert driver.closed_at is not None  # the session was ended, not left to the timeout

    def at(text: str) -> int:
        found = [i for i, line in enumerate(log) if text in line]
        assert found, (text, log)
        return found[0]

    # the robots first, then the sessions, then the worker ends and closes the database
    assert at("robot links closed (robots stopped)") < at("Socket.IO clients disconnected") < at("robot-dashboard stopped")
    assert at("robot links closed (robots stopped)") < at("Worker exiting")
    assert not any("Traceback" in line for line in log), "\n".join(log)
    assert not agent.proc.poll()  # the robot's agent is unharmed


def test_sigterm_ends_open_camera_streams_instead_of_waiting_for_them(stack):
    """An MJPEG viewer (the fan-out's and a downscaled one) and a Socket.IO watcher do not hold
    the stop for the graceful timeout: the camera package ends its streams when it shuts down."""
    from serving_support import Watcher, viewer_token

    agent, server, monitor = stack
    token = viewer_token(server)
    host, port = server.url[7:].split(":")
    streams = []
    for query in ("", "?width=160"):
        s = socket.create_connection((host, int(port)), timeout=10)
        s.sendall(f"GET /api/camera/{ROBOT}/front/mjpeg{query} HTTP/1.1\r\nHost: {host}\r\n"
                  f"Authorization: Bearer {token}\r\n\r\n".encode())
        assert s.recv(65536).startswith(b"HTTP/1.1 200")
        streams.append(s)
    watcher = Watcher(server, token)
    assert wait_for(lambda: len(watcher.frames) > 0, 10)
    sent_at = time.monotonic()
    os.kill(server.proc.pid, signal.SIGTERM)
    for s in streams:  # each stream ends (EOF) rather than being cut when the process dies
        s.settimeout(GRACEFUL_S)
        while s.recv(65536):
            pass
    rc = server.proc.wait(timeout=GRACEFUL_S + 5)
    exited_after = time.monotonic() - sent_at
    print(f"with camera streams open: exited {exited_after:.2f} s after SIGTERM")
    assert rc == 0 and exited_after < GRACEFUL_S - 1, (exited_after, "\n".join(server.lines))  # not held till the timeout
    assert not any("still running at exit" in line or "Traceback" in line for line in server.lines), "\n".join(server.lines)
    for s in streams:
        s.close()
    watcher.close()
