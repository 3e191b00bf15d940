"""The agent side of the robot link: handshake with a token, then one session per client.

Each session has a small queue for replies and events and one latest-value slot per
subscribed stream. Its writer sends control messages first, then the newest value of each
stream; while the client is slow, newer frames replace older ones in the slot, so nothing
piles up. A client whose control queue overflows (it never reads) is disconnected.

Before a client has shown the token it costs the agent little: its first frame (the hello)
may be at most HELLO_MAX bytes, and is refused by its length alone before its body is read;
at most MAX_PENDING connections may be in the handshake at once, MAX_CLIENTS in all.
"""

from __future__ import annotations

import asyncio
import hmac
import itertools
import logging
import socket
import ssl
import time
from pathlib import Path
from typing import TYPE_CHECKING

from robot_link.addresses import parse_listen
from robot_link.protocol import (HEADER, VERSION, Ack, Call, ClearEStop, Drive, DriveAck, EStop, Error, FrameReader,
                                 Hello, Ping, Pong, ProtocolError, Subscribe, Unsubscribe, Welcome, decode_body,
                                 encode)
from robot_link.ratelimit import TokenBucket

if TYPE_CHECKING:
    from ..agent import Agent

log = logging.getLogger("robot_agent.link")
HANDSHAKE_TIMEOUT = 5.0
HELLO_MAX = 4096  # a hello is a version, a token of at most 512 characters and a name
MAX_PENDING = 16  # connections that have not yet shown the token
MAX_CLIENTS = 64
CONTROL_QUEUE = 256
SEND_BUFFER = 16 * 1024  # small kernel and transport buffers: dropping follows what the client reads
MESSAGE_RATE = 400  # messages per second per client, on average
DRIVE_RATE = 60  # drive commands per second per client
_ids = itertools.count(1)


class Session:
    def __init__(self, agent: "Agent", reader: asyncio.StreamReader, writer: asyncio.StreamWriter):
        self.agent, self.reader, self.writer = agent, reader, writer
        self.id = f"link-{next(_ids)}"
        self.client = ""
        self.control: asyncio.Queue[bytes] = asyncio.Queue(CONTROL_QUEUE)
        self.slots: dict[str, bytes] = {}
        self.windows: dict[str, int] = {}  # stream -> frames allowed in flight (0: no limit)
        self.inflight: dict[str, int] = {}
        self.wake = asyncio.Event()
        self.closed = False
        self.rate = TokenBucket(MESSAGE_RATE, MESSAGE_RATE)
        self.drive_rate = TokenBucket(DRIVE_RATE, DRIVE_RATE / 2)
        self.refused = 0
        self.authenticated = False
        self.task: asyncio.Task | None = None  # the task in run()

    # -- outgoing -------------------------------------------------------------------------------
    def send(self, msg) -> None:
        if self.closed:
            return
        try:
            self.control.put_nowait(encode(msg))
            self.wake.set()
        except asyncio.QueueFull:
            log.warning("%s (%s) does not read its messages; disconnecting", self.id, self.client)
            self.close()

    def offer(self, stream: str, frame: bytes) -> None:
        """Called by the stream hub: replace this stream's pending value with the newest."""
        self.slots[stream] = frame
        self.wake.set()

    async def _writer_loop(self) -> None:
        while not self.closed:
            await self.wake.wait()
            self.wake.clear()
            while not self.control.empty():
                self.writer.write(self.control.get_nowait())
                await self.writer.drain()
            for stream in list(self.slots):
                window = self.windows.get(stream, 0)
                if window and self.inflight.get(stream, 0) >= window:
                    continue  # the slot keeps only the newest frame until the client acks
                frame = self.slots.pop(stream, None)
                if frame is not None:
                    self.inflight[stream] = self.inflight.get(stream, 0) + 1
                    self.writer.write(frame)
                    await self.writer.drain()  # waits while the client is behind
                if not self.control.empty():
                    self.wake.set()
                    break

    # -- incoming -------------------------------------------------------------------------------
    async def run(self) -> None:
        self.task = asyncio.current_task()  # so the agent's stop can wait for this session to end
        peer = self.writer.get_extra_info("peername") or "unix"
        sock = self.writer.get_extra_info("socket")
        if sock is not None:
            try:
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, SEND_BUFFER)
            except OSError:
                pass
        self.writer.transport.set_write_buffer_limits(high=SEND_BUFFER)
        frames = FrameReader()
        writer_task = None
        try:
            hello = await asyncio.wait_for(self._first_message(), HANDSHAKE_TIMEOUT)
            if hello is None:
                return
            self.authenticated = True
            self.client = hello.client or self.id
            log.info("%s connected from %s as %r", self.id, peer, self.client)
            writer_task = asyncio.create_task(self._writer_loop())
            self.send(Welcome(robot=self.agent.describe()))
            while not self.closed:
                data = await self.reader.read(65536)
                if not data:
                    break
                try:
                    bodies = frames.feed(data)
                except ProtocolError as exc:
                    self.send(Error(code=exc.code, message=exc.message))
                    break
                for body in bodies:
                    await self._handle_body(body)
        except (asyncio.TimeoutError, ConnectionError, ssl.SSLError, OSError) as exc:
            log.info("%s closed: %s", self.id, type(exc).__name__)
        finally:
            self.closed = True
            self.agent.session_closed(self)
            if writer_task is not None:
                writer_task.cancel()
                await asyncio.gather(writer_task, return_exceptions=True)
            try:
                self.writer.close()
                await asyncio.wait_for(self.writer.wait_closed(), 1)
            except Exception:
                pass
            log.info("%s (%s) disconnected", self.id, self.client)

    async def _first_message(self) -> Hello | None:
        """Read exactly the first frame (what follows it stays in the reader for the session)."""
        try:
            (size,) = HEADER.unpack(await self.reader.readexactly(HEADER.size))
            if size > HELLO_MAX:
                await self._refuse("too_large", f"a hello is at most {HELLO_MAX} bytes, not {size}")
                return None
            body = await self.reader.readexactly(size)
        except asyncio.IncompleteReadError:
            return None
        try:
            msg = decode_body(body)
        except ProtocolError as exc:
            await self._refuse(exc.code, exc.message)
            return None
        if not isinstance(msg, Hello):
            await self._refuse("handshake", "the first message must be hello")
            return None
        if msg.version != VERSION:
            await self._refuse("version", f"this agent speaks version {VERSION}, not {msg.version}")
            return None
        if not hmac.compare_digest(msg.token.encode(), self.agent.token.encode()):
            log.warning("refused a client with a wrong token")
            await self._refuse("auth", "wrong token")
            return None
        return msg

    async def _refuse(self, code: str, message: str) -> None:
        self.writer.write(encode(Error(code=code, message=message)))
        try:
            await asyncio.wait_for(self.writer.drain(), 1)
        except Exception:
            pass

    async def _handle_body(self, body: bytes) -> None:
        if not self.rate.take():
            self.refused += 1
            if self.refused > 2 * MESSAGE_RATE:
                log.warning("%s floods the link; disconnecting", self.id)
                self.close()
            elif self.refused % 50 == 1:
                self.send(Error(code="rate_limited", message="too many messages; slow down"))
            return
        try:
            msg = decode_body(body)
        except ProtocolError as exc:
            self.send(Error(code=exc.code, message=exc.message))
            return
        agent = self.agent
        if isinstance(msg, Ping):
            self.send(Pong(id=msg.id, sent=msg.sent, agent_time=time.time()))
        elif isinstance(msg, Drive):
            if not self.drive_rate.take():
                self.send(DriveAck(seq=msg.seq, v=0.0, omega=0.0, at=time.time(), held="rate limited"))
                return
            decision = agent.drive(self.id, msg.v, msg.omega, sent=msg.sent)
            self.send(DriveAck(seq=msg.seq, v=decision.v, omega=decision.omega, at=time.time(), held=decision.held))
        elif isinstance(msg, Subscribe):
            self.windows[msg.stream], self.inflight[msg.stream] = msg.window, 0
            if not agent.hub.subscribe(msg.stream, self):
                self.send(Error(code="unknown_stream", message=f"no stream {msg.stream!r}"))
        elif isinstance(msg, Ack):
            self.inflight[msg.stream] = max(0, self.inflight.get(msg.stream, 0) - 1)
            self.wake.set()
        elif isinstance(msg, Unsubscribe):
            agent.hub.unsubscribe(msg.stream, self)
            self.slots.pop(msg.stream, None)
        elif isinstance(msg, EStop):
            agent.safety.estop(msg.reason or f"e-stop from {self.client}")
        elif isinstance(msg, ClearEStop):
            agent.safety.clear_estop()
        elif isinstance(msg, Call):  # calls may take a while: never block drive commands
            task = asyncio.create_task(agent.call(msg))
            task.add_done_callback(lambda t: self.send(t.result()) if not t.cancelled() else None)
        else:
            self.send(Error(code="unexpected", message=f"a client does not send {msg.t!r}"))

    def close(self) -> None:
        self.closed = True
        self.wake.set()
        try:
            self.writer.transport.abort()
        except Exception:
            pass


async def serve(agent: "Agent", address: str, tls: ssl.SSLContext | None = None) -> asyncio.AbstractServer:
    kind, where = parse_listen(address)

    async def handle(reader, writer):
        pending = sum(1 for s in agent.sessions if not s.authenticated)
        if pending >= MAX_PENDING or len(agent.sessions) >= MAX_CLIENTS:
            log.warning("refused a connection: %d in the handshake, %d in all", pending, len(agent.sessions))
            writer.transport.abort()
            return
        session = Session(agent, reader, writer)
        agent.sessions.add(session)
        await session.run()

    if kind == "unix":
        path = Path(where)
        path.parent.mkdir(parents=True, exist_ok=True)
        if path.exists() or path.is_symlink():
            path.unlink()
        server = await asyncio.start_unix_server(handle, path=str(path))
        path.chmod(0o600)  # the token is the gate; the socket file is ours only as well
        return server
    host, port = where
    return await asyncio.start_server(handle, host=host, port=port, ssl=tls)
