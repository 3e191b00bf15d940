"""A client that floods ``drive`` on /teleop without waiting for acknowledgements (#20 point 1),
against the real stack: a robot-agent process and a `dashboard serve` process linked to it,
driven by hand-written Socket.IO clients over a real WebSocket. The robot's output is read from
the agent itself (its safety's output), by a link of the test's own."""

from __future__ import annotations

import itertools
import json
import threading
import time

import pytest
import websocket
from helpers import PASSWORD, cli, wait_for
from servers import AgentProcess, LiveServer

from dashboard.robots.link import RobotLink

ROBOT = "testbot"
FLOOD_EVENTS, FLOOD_SECONDS = 20_000, 2.0


class Stack:
    def __init__(self, tmp_path):
        self.agent = AgentProcess(tmp_path / "agent", robot=ROBOT)
        data_dir = tmp_path / "dashboard"
        self.server = LiveServer(data_dir, "--robot", self.agent.address, "--robot-token-file",
                                 str(self.agent.token_file))
        self.tokens = {}
        for name, role in (("ada", "operator"), ("bob", "operator")):
            assert cli("users", "add", name, "--role", role, data_dir=data_dir, input=PASSWORD + "\n").returncode == 0
            self.tokens[name] = cli("tokens", "create", "--user", name, data_dir=data_dir).stdout.strip().splitlines()[-1]
        self.robot = RobotLink(self.agent.address, self.agent.token, client_name="test-monitor").start()
        assert self.robot.wait_online(10)

    def output(self) -> float:
        """What the agent's safety tells the robot now (m/s)."""
        return self.robot.call("state", timeout=2)["safety"]["output"]["v"]

    def stop(self):
        self.robot.stop()
        self.server.stop()
        self.agent.stop()


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    s = Stack(tmp_path_factory.mktemp("flood"))
    yield s
    s.stop()


class Client:
    """A hand-driven Engine.IO 4 / Socket.IO 5 client of /teleop that can send without waiting."""

    def __init__(self, stack: Stack, user: str):
        url = stack.server.url.replace("http://", "ws://") + "/socket.io/?EIO=4&transport=websocket"
        self.ws = websocket.create_connection(url, timeout=10)
        assert self.ws.recv().startswith("0{")  # engine.io open
        self.ws.send("40/teleop," + json.dumps({"token": stack.tokens[user]}))
        assert self.ws.recv().startswith("40/teleop,{")
        self.replies: dict[int, dict] = {}
        self.disconnected = False  # the server closed this connection's namespace
        self.ids = itertools.count(1)
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self):
        while True:
            try:
                msg = self.ws.recv()
            except Exception:
                return
            if msg == "2":
                self.ws.send("3")  # engine.io ping -> pong
            elif isinstance(msg, str) and msg.startswith("43/teleop,"):
                body = msg[len("43/teleop,"):]
                self.replies[int(body[:body.index("[")])] = json.loads(body[body.index("["):])[0]
            elif isinstance(msg, str) and msg.startswith("41/teleop"):
                self.disconnected = True

    def emit(self, event: str, data: dict) -> int:
        ack_id = next(self.ids)
        self.ws.send(f"42/teleop,{ack_id}" + json.dumps([event, data]))
        return ack_id

    def call(self, event: str, data: dict, timeout: float = 5) -> dict:
        ack_id = self.emit(event, data)
        assert wait_for(lambda: ack_id in self.replies, timeout), (event, "no reply")
        return self.replies[ack_id]

    def close(self):
        self.ws.close()
        self._thread.join(5)


def drive_until_moving(stack: Stack, client: Client) -> int:
    """Drive like the page does (20 Hz, waiting for each answer) until the robot moves; the
    next seq. The first commands are held until the dashboard sees the camera."""
    assert client.call("acquire", {"robot": ROBOT})["ok"]
    deadline = time.monotonic() + 10
    for seq in itertools.count(1):
        ack = client.call("drive", {"robot": ROBOT, "v": 0.2, "omega": 0.0, "seq": seq})
        assert ack["ok"], ack
        if stack.output() > 0.15:
            return seq + 1
        assert time.monotonic() < deadline, f"the robot did not move: {ack}"
        time.sleep(0.05)


def flood(client: Client, first_seq: int) -> int:
    """Up to FLOOD_EVENTS drive events in at most FLOOD_SECONDS, not waiting for any answer."""
    deadline, sent = time.monotonic() + FLOOD_SECONDS, 0
    try:
        for seq in range(first_seq, first_seq + FLOOD_EVENTS):
            client.ws.send(f'42/teleop,{seq}["drive",{{"robot":"{ROBOT}","v":0.2,"omega":0,"seq":{seq}}}]')
            sent += 1
            if time.monotonic() > deadline:
                break
    except (OSError, websocket.WebSocketException):
        pass  # the server may close the connection under the flood
    return sent


def zero_within(stack: Stack, seconds: float) -> float | None:
    """Seconds until the robot's output is zero, if within ``seconds``."""
    start = time.monotonic()
    while time.monotonic() - start < seconds:
        if stack.output() == 0.0:
            return time.monotonic() - start
        time.sleep(0.01)
    return None


@pytest.mark.parametrize("then", ["goes_silent", "disconnects"])
def test_a_drive_flood_stops_the_robot_within_a_second(stack, then):
    ada = Client(stack, "ada")
    seq = drive_until_moving(stack, ada)
    sent = flood(ada, seq)
    assert sent >= 500, f"only {sent} events could be sent"  # 25x the command rate, at least
    if then == "disconnects":
        ada.close()
    waited = zero_within(stack, 1.0)
    assert waited is not None, f"the robot still moves 1 s after a flood of {sent} events"
    time.sleep(1.5)  # and stays stopped while any backlog drains
    assert stack.output() == 0.0
    if then == "goes_silent":
        # events handled after the cut-off are answered ("", 400) by Flask-SocketIO: no such client
        answers = [r for r in ada.replies.values() if isinstance(r, dict)]
        flooded = [r for r in answers if not r["ok"] and r["error"]["code"] == "flooding"]
        assert flooded and wait_for(lambda: ada.disconnected, 5)  # cut off, and told why
    bob = Client(stack, "bob")  # the lease is free and the dashboard answers at once
    started = time.monotonic()
    assert bob.call("acquire", {"robot": ROBOT}, timeout=2)["ok"]
    assert time.monotonic() - started < 0.5
    bob.close()


def stop_after_bursts(stack: Stack, action: str) -> float:
    """Bursts of drive events, then ``action`` right behind the last one; the seconds from
    sending it until the robot's output read zero. Checks that nothing queued restarts it."""
    ada = Client(stack, "ada")
    seq = drive_until_moving(stack, ada)
    for burst in range(3):  # 150 events in 0.6 s: at most 36 of them go on to the robot
        for _ in range(50):
            ada.emit("drive", {"robot": ROBOT, "v": 0.2, "omega": 0.0, "seq": seq})
            seq += 1
        if burst < 2:
            time.sleep(0.3)  # under the 0.5 s deadman, so that the robot is still moving
    assert stack.output() > 0.15  # still moving: the stop has something to stop
    sent_at = time.monotonic()
    if action == "disconnect":
        ada.ws.close()
    else:
        ada.emit(action, {"robot": ROBOT, "seq": seq - 1} if action == "stop" else {"robot": ROBOT})
    assert zero_within(stack, 1.0) is not None, f"{action}: the robot still moves after 1 s"
    took = time.monotonic() - sent_at
    time.sleep(0.7)  # past the deadman: nothing that was queued restarted it
    assert stack.output() == 0.0
    if action != "disconnect":
        codes = {r.get("error", {}).get("code") for r in ada.replies.values() if isinstance(r, dict)}
        assert "rate_limited" in codes and "flooding" not in codes
    if action == "estop":
        stack.robot.clear_estop()
    ada.close()
    return took


@pytest.mark.parametrize("action", ["stop", "estop", "release", "disconnect"])
def test_a_driver_sending_too_fast_is_stopped_by_its_stop_within_100_ms(stack, action):
    """Bursts of drive events without waiting for answers, far over the allowed command rate
    (refused beyond it) but under the flood bound: the driver's own stop, e-stop or release,
    sent right behind a burst, or its connection closing, takes effect within 100 ms (plus the
    20 ms of reading the output), and no drive command sent before it moves the robot after.
    Up to three runs: a stop queued behind a backlog is late in every run; this shared machine
    alone sometimes delays a process by more than 100 ms."""
    # the bound is 100 ms for the driver's own stop and e-stop (release too); a closed
    # connection must stop the robot within 1 s: 0.3 s leaves room for the dashboard's clean-up
    bound = 0.3 if action == "disconnect" else 0.12
    took = []
    for _ in range(3):
        took.append(stop_after_bursts(stack, action))
        if took[-1] < bound:
            break
    assert min(took) < bound, f"{action}: zero after {[round(t * 1000) for t in took]} ms"
