"""Stream hub: each backend value is encoded once and offered to every subscribed client as its
latest value (a slow reader gets the newest frame, never a backlog)."""

from __future__ import annotations

import time
from typing import Any, Callable

from robot_link.protocol import Data, encode

READ_DEMAND_S = 2.0  # a read of a stream's latest value keeps the stream wanted this long


class StreamHub:
    def __init__(self):
        self._seq: dict[str, int] = {}
        self._latest: dict[str, Data] = {}
        self._subscribers: dict[str, set] = {}  # stream -> sessions with .offer(stream, frame)
        self._listeners: list[Callable[[Data], None]] = []  # in-process consumers (AIDO)
        self.known: dict[str, str] = {}  # stream -> format
        self._read_at: dict[str, float] = {}  # stream -> monotonic time of the last latest()
        self._holders: dict[str, set] = {}  # stream -> in-process consumers that poll latest()

    def declare(self, stream: str, fmt: str) -> None:
        self.known[stream] = fmt

    def publish(self, stream: str, payload: bytes | dict[str, Any], stamp: float, fmt: str) -> Data:
        seq = self._seq.get(stream, 0) + 1
        self._seq[stream] = seq
        msg = Data(stream=stream, seq=seq, stamp=stamp, sent=time.time(), format=fmt, payload=payload)
        self._latest[stream] = msg
        subs = self._subscribers.get(stream)
        if subs:
            frame = encode(msg)  # once, shared by every subscriber
            for session in list(subs):
                session.offer(stream, frame)
        for listener in self._listeners:
            listener(msg)
        return msg

    def latest(self, stream: str) -> Data | None:
        self._read_at[stream] = time.monotonic()
        return self._latest.get(stream)

    def hold(self, stream: str, holder) -> None:
        """Keep ``stream`` wanted for ``holder`` (an in-process reader of latest(), such as the
        AIDO endpoint, which needs a fresh value at its first read) until it is released."""
        self._holders.setdefault(stream, set()).add(holder)

    def release(self, stream: str, holder) -> None:
        self._holders.get(stream, set()).discard(holder)

    def wanted(self, stream: str) -> bool:
        """Whether anyone consumes ``stream``: a subscribed session, an in-process listener or
        holder, or a reader of its latest value in the last READ_DEMAND_S. A producer may skip
        work (rendering a camera) for a stream nobody wants."""
        return bool(self._subscribers.get(stream) or self._listeners or self._holders.get(stream)
                    or time.monotonic() - self._read_at.get(stream, float("-inf")) < READ_DEMAND_S)

    def subscribe(self, stream: str, session) -> bool:
        if stream not in self.known:
            return False
        self._subscribers.setdefault(stream, set()).add(session)
        return True

    def unsubscribe(self, stream: str, session) -> None:
        self._subscribers.get(stream, set()).discard(session)

    def drop(self, session) -> None:
        for subs in self._subscribers.values():
            subs.discard(session)

    def listen(self, fn: Callable[[Data], None]) -> None:
        self._listeners.append(fn)
