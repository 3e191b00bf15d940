"""z2 envelopes over pipes: concatenated CBOR maps, read one item at a time, unbuffered
(a buffered reader with read-ahead hides items from select(), and pipes return short reads).
An item from the agent is at most MAX_ITEM bytes: its answers are commands and control codes."""

from __future__ import annotations

import io
import os
import select
import time
from typing import Any, BinaryIO

import cbor2

MAX_ITEM = 1024 * 1024


class WireError(Exception):
    pass


class DeadPeer(WireError):
    """The agent did not answer in time, or closed its end."""


class TooLarge(WireError):
    """The agent sent a message larger than MAX_ITEM."""


class _Exact(io.RawIOBase):
    """A file-like reader over a file descriptor: read(n) returns exactly n bytes or raises."""

    def __init__(self, fd: int, deadline: float | None, limit: int):
        super().__init__()
        self.fd, self.deadline, self.limit, self.left = fd, deadline, limit, limit
        self.too_large = False

    def readable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return False

    def read(self, n: int) -> bytes:
        if n > self.left:  # refused before anything of it is read or allocated
            self.too_large = True
            raise TooLarge(f"a message from the agent is larger than {self.limit} bytes")
        self.left -= n
        out = bytearray()
        while len(out) < n:
            timeout = None if self.deadline is None else max(0.0, self.deadline - time.monotonic())
            ready, _, _ = select.select([self.fd], [], [], timeout)
            if not ready:
                raise DeadPeer("the agent did not answer in time")
            chunk = os.read(self.fd, n - len(out))
            if not chunk:
                raise DeadPeer("the agent closed its output")
            out += chunk
        return bytes(out)


def read_item(fd: int, timeout: float | None, limit: int = MAX_ITEM) -> Any:
    deadline = None if timeout is None else time.monotonic() + timeout
    source = _Exact(fd, deadline, limit)
    try:
        return cbor2.CBORDecoder(source).decode()
    except (DeadPeer, TooLarge):
        raise
    except Exception as exc:
        if source.too_large:  # cbor2 reports it as a decoding error of its own
            raise TooLarge(f"a message from the agent is larger than {limit} bytes") from None
        raise WireError(f"not valid CBOR from the agent: {type(exc).__name__}: {exc}") from None


def write_item(fh: BinaryIO, item: Any) -> None:
    try:
        fh.write(cbor2.dumps(item))
        fh.flush()
    except (BrokenPipeError, OSError) as exc:
        raise DeadPeer(f"cannot write to the agent: {exc}") from None


def topic(name: str, data: Any, timing: dict | None = None) -> dict:
    return {"compat": ["z2"], "topic": name, "data": data, "timing": timing or {}}


def control(code: str, data: Any = None) -> dict:
    msg = {"control": code}
    if data is not None:
        msg["data"] = data
    return msg
