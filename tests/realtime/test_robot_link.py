"""The robot link against a real robot-agent process: handshake, auth, delivery, safety."""

import socket
import statistics
import time

import cbor2
import pytest
import dashboard
import robot_link
from helpers import wait_for

from robot_link.protocol import Ack, Error, FrameReader, Hello, Ping, Subscribe, Welcome, decode_body, encode


class Raw:
    """A hand-driven client, to misbehave on purpose."""

    def __init__(self, agent, token=None, hello=True):
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self.sock.settimeout(5)
        self.sock.connect(str(agent.socket))
        self.reader = FrameReader()
        self.pending = []
        if hello:
            self.send(Hello(version=1, token=token or agent.token, client="raw"))

    def send(self, msg):
        self.sock.sendall(encode(msg))

    def send_raw(self, obj):
        body = cbor2.dumps(obj)
        self.sock.sendall(len(body).to_bytes(4, "big") + body)

    def read(self, timeout=5):
        self.sock.settimeout(timeout)
        while not self.pending:
            data = self.sock.recv(65536)
            if not data:
                raise ConnectionError("closed by the agent")
            self.pending += self.reader.feed(data)
        return decode_body(self.pending.pop(0))

    def read_until(self, kind, timeout=5):
        deadline = time.time() + timeout
        while time.time() < deadline:
            msg = self.read(timeout=max(0.01, deadline - time.time()))
            if msg.t == kind:
                return msg
        raise TimeoutError(kind)



def velocity(link):
    return link.latest["telemetry"].payload["velocity"]["v"]


def test_handshake_describes_the_robot(agent):
    raw = Raw(agent)
    welcome = raw.read()
    assert isinstance(welcome, Welcome)
    robot = welcome.robot
    assert robot["name"] == "testbot" and robot["backend"] == "sim"
    assert {"drive", "estop", "camera"} <= set(robot["capabilities"])
    assert robot["cameras"][0]["stream"] == "camera/front"


@pytest.mark.parametrize("first,code", [
    (Hello(version=1, token="x" * 20, client="evil"), "auth"),
    (Hello(version=99, token="x" * 20, client="future"), "version"),
    (Ping(id=1, sent=0.0), "handshake"),
])
def test_handshake_refusals(agent, first, code):
    raw = Raw(agent, hello=False)
    if isinstance(first, Hello) and first.version == 99:
        first = Hello(version=99, token=agent.token, client="future")
    raw.send(first)
    err = raw.read()
    assert isinstance(err, Error) and err.code == code
    with pytest.raises(ConnectionError):
        raw.read()


def test_dashboard_link_client_with_wrong_token_stays_offline(agent):
    link = agent.link(token="wrong-token-wrong-token")
    time.sleep(1.0)
    assert not link.online and "auth" in (link.last_error or "")


def test_bad_messages_get_errors_and_the_session_goes_on(agent):
    raw = Raw(agent)
    raw.read()
    raw.send_raw({"t": "drive", "seq": 1, "v": float("nan"), "omega": 0})
    assert raw.read_until("error").code == "invalid"
    raw.send_raw({"t": "warp", "factor": 9})
    assert raw.read_until("error").code == "unknown_kind"
    raw.sock.sendall(b"\x00\x00\x00\x03\xff\xff\xff")
    assert raw.read_until("error").code == "malformed"
    raw.send_raw([1, 2, 3])
    assert raw.read_until("error").code == "malformed"
    raw.send(Ping(id=5, sent=time.time()))
    assert raw.read_until("pong").id == 5
    observer = agent.link()
    assert observer.wait_online() and wait_for(lambda: "telemetry" in observer.latest)
    assert velocity(observer) == 0.0  # nothing moved the robot


def test_the_dashboard_client_never_sends_a_bad_message(agent):
    """A value the agent would refuse is refused before it is sent, as a LinkError (what a
    package expects of a robot), and the link stays up."""
    from dashboard.robots.link import LinkError

    link = agent.link()
    assert link.wait_online()
    with pytest.raises(LinkError, match=r"cannot send call: call: method: "):
        link.call("m" * 201)
    with pytest.raises(LinkError, match=r"cannot send drive: drive: v: Expected a finite number"):
        link.drive(float("inf"), 0.0)
    assert link.online and link.call("describe")["name"] == "testbot"
    assert link.wait_ack(link.drive(0.0, 0.0), 5).v == 0.0


def test_ping_measures_latency_and_clock_offset(agent):
    link = agent.link()
    assert link.wait_online()
    assert wait_for(lambda: len(link.rtts) >= 2, timeout=4)
    assert 0 < link.latency_ms() < 50
    assert abs(link.clock_offset()) < 0.05  # same machine, same clock


def test_camera_frames_arrive_with_stamps(agent):
    link = agent.link()
    frames = []
    link.subscribe("camera/front", frames.append)
    assert link.wait_online() and wait_for(lambda: len(frames) >= 10, timeout=5)
    assert all(f.payload[:2] == b"\xff\xd8" for f in frames)
    seqs = [f.seq for f in frames]
    assert seqs == sorted(seqs)
    assert all(f.stamp <= f.sent for f in frames)
    fps = (len(frames) - 1) / (frames[-1].stamp - frames[0].stamp)
    assert 10 < fps < 40  # 30 nominal; a loaded 2-core machine renders slower (19 seen under 4 helpers)


def slow_read(raw, seconds=4.0, pause=0.25, ack=False):
    ages, seqs = [], []
    end = time.time() + seconds
    while time.time() < end:  # consume about 4 frames per second of a 30 fps stream
        msg = raw.read_until("data")
        ages.append(time.time() - msg.stamp)
        seqs.append(msg.seq)
        time.sleep(pause)
        if ack:
            raw.send(Ack(stream=msg.stream, seq=msg.seq))
    return ages, seqs


def test_slow_reader_backlog_is_bounded_by_small_buffers(agent):
    raw = Raw(agent)
    raw.read()
    raw.send(Subscribe(stream="camera/front"))
    ages, seqs = slow_read(raw, seconds=6)
    assert max(b - a for a, b in zip(seqs, seqs[1:])) >= 4  # frames were dropped, not queued
    first, last = statistics.mean(ages[4:8]), statistics.mean(ages[-4:])
    assert last < 1.5 and last <= first + 0.3, ages  # bounded (a few frames of buffer), not growing


def test_slow_reader_with_a_window_always_gets_the_newest_frame(agent):
    raw = Raw(agent)
    raw.read()
    raw.send(Subscribe(stream="camera/front", window=1))
    ages, seqs = slow_read(raw, seconds=4, ack=True)
    assert len(seqs) >= 10 and min(b - a for a, b in zip(seqs, seqs[1:])) >= 4
    assert max(ages[1:]) < 0.3, ages  # one frame period plus the reader's own pause


def test_a_client_that_never_reads_is_disconnected_others_unaffected(agent):
    other = agent.link()
    assert other.wait_online()
    raw = Raw(agent)
    raw.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    raw.send(Subscribe(stream="camera/front"))
    closed = False
    for i in range(3000):
        try:
            raw.send(Ping(id=i, sent=0.0))
        except OSError:
            closed = True
            break
        time.sleep(0.001)
    assert closed
    assert other.online and other.call("state")["clients"] >= 1


def test_flood_of_commands_is_rate_limited(agent):
    link = agent.link()
    assert link.wait_online()
    seqs = [link.drive(0.0, 0.0) for _ in range(300)]
    assert wait_for(lambda: link.ack(seqs[-1]) is not None, timeout=5)
    held = [link.ack(s).held for s in seqs if link.ack(s)]
    assert "rate limited" in held
    assert link.call("state")["clients"] >= 1  # still answering


def test_deadman_stops_the_robot_when_commands_stop(agent):
    link = agent.link()
    assert link.wait_online() and wait_for(lambda: "telemetry" in link.latest)
    for _ in range(20):
        link.drive(0.3, 0.0)
        time.sleep(0.05)
    assert wait_for(lambda: velocity(link) > 0.2, timeout=1)
    last = time.time()
    assert wait_for(lambda: velocity(link) == 0.0, timeout=2)
    stopped_after = time.time() - last
    assert 0.4 < stopped_after < 0.85, stopped_after  # 0.5 s deadman + braking + telemetry period
    assert any(e.name == "deadman" for e in link.events)


def test_driver_link_loss_stops_at_once_and_one_driver_at_a_time(agent):
    driver, observer = agent.link(), agent.link()
    assert driver.wait_online() and observer.wait_online()
    assert wait_for(lambda: "telemetry" in observer.latest)
    for _ in range(10):
        driver.drive(0.3, 0.0)
        time.sleep(0.05)
    seq = observer.drive(0.1, 0.0)
    assert wait_for(lambda: observer.ack(seq) is not None)
    assert "driving" in observer.ack(seq).held
    assert wait_for(lambda: velocity(observer) > 0.2)
    driver.drive(0.3, 0.0)
    driver.stop()  # the link drops while driving
    t = time.time()
    assert wait_for(lambda: velocity(observer) == 0.0, timeout=1)
    assert time.time() - t < 0.35  # well before the 0.5 s deadman


def test_estop_latches_until_cleared(agent):
    link = agent.link()
    assert link.wait_online()
    link.estop("test")
    assert wait_for(lambda: any(e.name == "estop" and e.data["engaged"] for e in link.events))
    seq = link.drive(0.3, 0)
    assert wait_for(lambda: link.ack(seq) is not None)
    assert link.ack(seq).held == "e-stop is engaged" and link.ack(seq).v == 0
    assert link.call("state")["safety"]["estop"] is True
    link.clear_estop()
    assert wait_for(lambda: link.call("state")["safety"]["estop"] is False)
    seq = link.drive(0.3, 0)
    assert wait_for(lambda: link.ack(seq) is not None) and link.ack(seq).held is None


def test_calls_and_their_errors(agent):
    link = agent.link()
    assert link.wait_online()
    described = link.call("describe")
    assert described["name"] == "testbot" and described["agent_version"] == robot_link.__version__
    assert robot_link.__version__ == dashboard.__version__  # one release, one version
    assert link.call("sim.set_illumination", {"value": 0.5}) == {"illumination": 0.5}
    with pytest.raises(Exception, match="between 0"):
        link.call("sim.set_illumination", {"value": "bright"})
    with pytest.raises(Exception, match="no method"):
        link.call("self_destruct")


def test_reconnects_after_the_agent_restarts(agent):
    link = agent.link()
    assert link.wait_online()
    agent.stop()
    assert wait_for(lambda: not link.online, timeout=5)
    assert link.status()["status"] == "offline"
    # A connected session ends cleanly on SIGTERM, not cancelled mid-close with a logged traceback.
    assert agent.proc.returncode == 0 and not [line for line in agent.lines if "Traceback" in line or "ERROR" in line]
    agent.start()
    assert link.wait_online(timeout=15)
    assert link.call("describe")["name"] == "testbot"


def test_tcp_link_with_tls(tmp_path):
    import ssl
    import subprocess

    from servers import AgentProcess, free_port

    from dashboard.robots.link import RobotLink

    cert, key = tmp_path / "agent.crt", tmp_path / "agent.key"
    subprocess.run(["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "1", "-subj", "/CN=127.0.0.1",
                    "-addext", "subjectAltName=IP:127.0.0.1", "-keyout", str(key), "-out", str(cert)],
                   check=True, capture_output=True)
    port = free_port()
    proc = AgentProcess(tmp_path / "agent", "--listen", f"tcp:127.0.0.1:{port}", "--tls-cert", str(cert),
                        "--tls-key", str(key))
    links = []
    try:
        trusted = RobotLink(f"tcp:127.0.0.1:{port}", proc.token, tls=ssl.create_default_context(cafile=str(cert)))
        plain = RobotLink(f"tcp:127.0.0.1:{port}", proc.token)
        untrusting = RobotLink(f"tcp:127.0.0.1:{port}", proc.token, tls=ssl.create_default_context())
        links = [trusted.start(), plain.start(), untrusting.start()]
        assert trusted.wait_online(10) and trusted.call("describe")["name"] == "testbot"
        time.sleep(1)
        assert not plain.online and not untrusting.online
        assert "CERTIFICATE_VERIFY_FAILED" in (untrusting.last_error or "")
    finally:
        for link in links:
            link.stop()
        proc.stop()


def test_dashboard_lists_several_robots(tmp_path, make_app, accounts_for):
    from servers import AgentProcess

    a = AgentProcess(tmp_path / "a", robot="alpha")
    token = a.token
    (tmp_path / "b").mkdir()
    (tmp_path / "b" / "agent.token").write_text(token)  # one token for the lab's agents
    b = AgentProcess(tmp_path / "b", robot="bravo")
    try:
        app = make_app(robots=[a.address, b.address], robot_token_file=a.token_file)
        st = app.extensions["robot_dashboard"]
        st.robots.start()
        assert wait_for(lambda: all(link.online for link in st.robots.links), timeout=10)
        assert wait_for(lambda: all(r["pose"] for r in st.robots.statuses()), timeout=5)
        tokens = accounts_for(app)
        listed = app.test_client().get("/api/robots", headers={"Authorization": f"Bearer {tokens['viewer']}"}).json
        assert sorted(r["name"] for r in listed) == ["alpha", "bravo"]
        assert all(r["status"] == "online" and r["backend"] == "sim" for r in listed)
        b.stop()
        assert wait_for(lambda: any(r["status"] == "offline" for r in st.robots.statuses()), timeout=5)
        st.robots.stop()
    finally:
        a.stop()
        b.stop()


def test_injected_link_delay_shows_in_the_latency_figure(tmp_path):
    """A TCP proxy between dashboard and agent adds 40 ms each way when switched on."""
    import socket as sockets
    import threading

    from servers import AgentProcess, free_port

    from dashboard.robots.link import LATENCY_WINDOW, RobotLink

    agent_port, proxy_port = free_port(), free_port()
    proc = AgentProcess(tmp_path / "agent", "--listen", f"tcp:127.0.0.1:{agent_port}")
    delay = {"s": 0.0}
    stop = threading.Event()
    listener = sockets.create_server(("127.0.0.1", proxy_port))
    listener.settimeout(0.2)

    def pump(src, dst):
        src.settimeout(0.2)
        while not stop.is_set():
            try:
                data = src.recv(65536)
            except sockets.timeout:
                continue
            except OSError:
                break
            if not data:
                break
            if delay["s"]:
                time.sleep(delay["s"])
            try:
                dst.sendall(data)
            except OSError:
                break

    def accept():
        while not stop.is_set():
            try:
                client, _ = listener.accept()
            except sockets.timeout:
                continue
            except OSError:  # the listener was closed
                break
            try:
                upstream = sockets.create_connection(("127.0.0.1", agent_port))
            except OSError:
                client.close()
                continue
            threading.Thread(target=pump, args=(client, upstream), daemon=True).start()
            threading.Thread(target=pump, args=(upstream, client), daemon=True).start()

    threading.Thread(target=accept, daemon=True).start()
    link = RobotLink(f"tcp:127.0.0.1:{proxy_port}", proc.token).start()
    try:
        assert link.wait_online(10)
        assert wait_for(lambda: len(link.rtts) >= 3, timeout=6)
        before = link.latency_ms()
        assert before < 20
        delay["s"] = 0.04
        switched = time.time()
        assert wait_for(lambda: link.latency_ms() > 70, timeout=LATENCY_WINDOW + 3)
        assert time.time() - switched <= LATENCY_WINDOW + 3  # within one window of pings
        # the clock offset estimate stays near zero: the delay is symmetric
        assert abs(link.clock_offset()) < 0.02
    finally:
        stop.set()
        link.stop()
        time.sleep(0.3)  # the proxy threads notice the stop before the listener goes
        listener.close()
        proc.stop()


def test_an_on_demand_stream_flows_only_while_someone_reads_it(agent, monkeypatch):
    from dashboard.robots import link as link_module

    monkeypatch.setattr(link_module, "ON_DEMAND_IDLE_S", 1.0)
    link = link_module.RobotLink(agent.address, agent.token).start()
    try:
        assert link.wait_online()
        time.sleep(0.5)
        assert "telemetry" not in link.latest  # nobody asked: nothing is received
        first = link.wanted("telemetry")  # the first read subscribes and waits for a value
        assert first is not None and "pose" in first.payload
        assert wait_for(lambda: link.wanted("telemetry").seq > first.seq + 5, 2)  # 20 Hz while read
        assert wait_for(lambda: "telemetry" not in link.latest, 4)  # unread for 1 s: dropped
        time.sleep(0.6)
        assert "telemetry" not in link.latest  # and unsubscribed: no value arrives any more
        assert link.wanted("telemetry") is not None  # read again: it comes again
    finally:
        link.stop()
