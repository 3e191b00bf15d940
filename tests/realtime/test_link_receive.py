"""The dashboard link's reader receives into one buffer it keeps (dashboard/robots/link.py,
RECV_BUFFER): messages larger than it, split over many receives, and many messages in one
receive arrive whole and unchanged, each with its own bytes (none overwritten by the next
receive). Against an agent on a real Unix socket that writes exactly what the test says."""

from __future__ import annotations

import os
import socket
import threading
import time

from helpers import wait_for

from dashboard.robots.link import RECV_BUFFER, RobotLink
from robot_link.protocol import Data, FrameReader, Hello, Subscribe, Welcome, decode_body, encode

STREAM = "camera/front"


def payload(seq: int, size: int) -> bytes:
    """Bytes that differ at every position between messages (seq in each 4-byte word)."""
    return (seq.to_bytes(2, "big") * (size // 2 + 1))[:size]


def data(seq: int, size: int) -> bytes:
    return encode(Data(stream=STREAM, seq=seq, stamp=float(seq), sent=float(seq), format="jpeg",
                       payload=payload(seq, size)))


class ScriptedAgent:
    """Accepts one link, answers its hello, waits for its subscription, then runs ``script``
    with the connected socket."""

    def __init__(self, path: str, script):
        self.server = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self.server.bind(path)
        self.server.listen(1)
        self.script, self.error = script, None
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        try:
            conn, _ = self.server.accept()
            conn.settimeout(10)
            reader, got = FrameReader(), []
            while not any(isinstance(m, Subscribe) for m in got):
                chunk = conn.recv(65536)
                assert chunk, "the link closed before it subscribed"
                for body in reader.feed(chunk):
                    msg = decode_body(body)
                    got.append(msg)
                    if isinstance(msg, Hello):
                        conn.sendall(encode(Welcome(robot={"name": "scripted", "streams": {STREAM: "jpeg"}})))
            self.script(conn)
            time.sleep(1)  # the link reads the last bytes before the connection ends
            conn.close()
        except Exception as exc:  # reported by the test
            self.error = exc
        finally:
            self.server.close()


def run(tmp_path, script) -> list[Data]:
    path = str(tmp_path / "agent.sock")
    agent = ScriptedAgent(path, script)
    received: list[Data] = []
    link = RobotLink(f"unix:{path}", "token")
    link.subscribe(STREAM, received.append, every=True)
    link.start()
    try:
        assert link.wait_online(10)
        agent.thread.join(15)
        assert agent.error is None, agent.error
        return received
    finally:
        link.stop()
        if os.path.exists(path):
            os.unlink(path)


def test_a_message_larger_than_the_buffer_arrives_whole_over_many_receives(tmp_path):
    size = 3 * RECV_BUFFER + 1234

    def script(conn):
        frame = data(1, size)
        for i in range(0, len(frame), 20000):  # small writes, with pauses: many partial receives
            conn.sendall(frame[i:i + 20000])
            time.sleep(0.002)
        conn.sendall(data(2, 100))

    received = run(tmp_path, script)
    assert wait_for(lambda: len(received) == 2, 5), [m.seq for m in received]
    assert [m.seq for m in received] == [1, 2]
    assert received[0].payload == payload(1, size)
    assert received[1].payload == payload(2, 100)


def test_many_messages_in_one_receive_each_keep_their_own_bytes(tmp_path):
    count, size = 40, 5000  # 200 KB in one write: more than the buffer holds at once

    def script(conn):
        conn.sendall(b"".join(data(seq, size) for seq in range(1, count + 1)))

    received = run(tmp_path, script)
    assert wait_for(lambda: len(received) == count, 5), len(received)
    assert [m.seq for m in received] == list(range(1, count + 1))
    assert all(m.payload == payload(m.seq, size) for m in received)  # none overwritten by a later receive
