"""z2 envelopes over pipes: concatenated CBOR maps, read one item at a time, unbuffered
(a buffered reader with read-ahead hides items from select(), and pipes return short reads)."""

from __future__ import annotations

import io
import os
import select
import time
from typing import Any, BinaryIO

import cbor2


class WireError(Exception):
    pass


class DeadPeer(WireError):
    """The agent did not answer in time, or closed its end."""


class _Exact(io.RawIOBase):
    """A file-like reader over a file descriptor: read(n) returns exactly n bytes or raises."""

    def __init__(self, fd: int, deadline: float | None):
        super().__init__()
        self.fd, self.deadline = fd, deadline

    def readable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return False

    def read(self, n: int) -> bytes:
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


def read_item(fd: int, timeout: float | None) -> Any:
    deadline = None if timeout is None else time.monotonic() + timeout
    try:
        return cbor2.CBORDecoder(_Exact(fd, deadline)).decode()
    except DeadPeer:
        raise
    except Exception as exc:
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
