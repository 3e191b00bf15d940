"""Robot link protocol, version 1 (docs/robot-link.md is the normative description).

A frame is a 4-byte big-endian length followed by that many bytes of one CBOR map. Each map
has a kind ``t``; the models below define every kind. Decoding never raises anything but
``ProtocolError``: a bad frame is answered with an error, it never crashes a peer.
"""

from __future__ import annotations

import math
import struct
from typing import Annotated, Any, Literal, Union

import cbor2
from pydantic import BaseModel, ConfigDict, Field, TypeAdapter, ValidationError

VERSION = 1
MAX_FRAME = 4 * 1024 * 1024  # a 640x480 JPEG is ~30 KB; this bounds memory per message
HEADER = struct.Struct(">I")


class ProtocolError(Exception):
    def __init__(self, code: str, message: str, fatal: bool = False):
        super().__init__(message)
        self.code, self.message, self.fatal = code, message, fatal


class _Msg(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, strict=True)


Finite = Annotated[float, Field(allow_inf_nan=False)]
Name = Annotated[str, Field(max_length=200)]


class Hello(_Msg):
    t: Literal["hello"] = "hello"
    version: int
    token: Annotated[str, Field(max_length=512)]
    client: Name = ""


class Welcome(_Msg):
    t: Literal["welcome"] = "welcome"
    version: int = VERSION
    robot: dict[str, Any]


class Ping(_Msg):
    t: Literal["ping"] = "ping"
    id: int
    sent: Finite


class Pong(_Msg):
    t: Literal["pong"] = "pong"
    id: int
    sent: Finite
    agent_time: Finite


class Call(_Msg):
    t: Literal["call"] = "call"
    id: int
    method: Name
    params: dict[str, Any] = Field(default_factory=dict)


class Reply(_Msg):
    t: Literal["reply"] = "reply"
    id: int
    result: Any = None
    error: dict[str, Any] | None = None


class Subscribe(_Msg):
    """``window`` > 0: at most that many frames of this stream are in flight until the client
    acknowledges them (``ack``), so a slow client always gets the newest frame next."""

    t: Literal["sub"] = "sub"
    stream: Name
    window: Annotated[int, Field(ge=0, le=100)] = 0


class Ack(_Msg):
    t: Literal["ack"] = "ack"
    stream: Name
    seq: int


class Unsubscribe(_Msg):
    t: Literal["unsub"] = "unsub"
    stream: Name


class Data(_Msg):
    """One value of a stream: a camera frame (``format`` "jpeg", ``payload`` the original bytes)
    or telemetry (``format`` "map", ``payload`` a map)."""

    t: Literal["data"] = "data"
    stream: Name
    seq: int
    stamp: Finite  # capture time (agent clock, UNIX seconds)
    sent: Finite  # when the agent handed it to the link
    format: Literal["jpeg", "map"]
    payload: bytes | dict[str, Any]


class Drive(_Msg):
    """Velocity command: ``v`` forward m/s, ``omega`` rad/s (counter-clockwise)."""

    t: Literal["drive"] = "drive"
    seq: int
    v: Finite
    omega: Finite
    # When the client sent it, on the agent's clock (UNIX s; the client's clock plus its estimate
    # of the offset, from pings). A moving command older than the agent's deadman is not applied.
    sent: Finite | None = Field(None, exclude_if=lambda value: value is None)


class DriveAck(_Msg):
    t: Literal["drive_ack"] = "drive_ack"
    seq: int
    v: Finite  # what was applied after validation, clamping and limits
    omega: Finite
    at: Finite
    held: str | None = None  # why the command was not applied (e-stop, another driver, ...)


class EStop(_Msg):
    t: Literal["estop"] = "estop"
    reason: Annotated[str, Field(max_length=200)] = ""


class ClearEStop(_Msg):
    t: Literal["clear_estop"] = "clear_estop"


class Event(_Msg):
    t: Literal["event"] = "event"
    name: Name
    at: Finite
    data: dict[str, Any] = Field(default_factory=dict)


class Error(_Msg):
    t: Literal["error"] = "error"
    code: Name
    message: Annotated[str, Field(max_length=2000)]
    ref: int | None = None


Message = Annotated[
    Union[Hello, Welcome, Ping, Pong, Call, Reply, Subscribe, Ack, Unsubscribe, Data, Drive, DriveAck,
          EStop, ClearEStop, Event, Error],
    Field(discriminator="t"),
]
_adapter: TypeAdapter = TypeAdapter(Message)
KINDS = {m.model_fields["t"].default for m in Message.__origin__.__args__}


def encode(msg: BaseModel) -> bytes:
    """One frame: length + canonical CBOR (canonical so that golden vectors are stable)."""
    body = cbor2.dumps(msg.model_dump(), canonical=True)
    if len(body) > MAX_FRAME:
        raise ProtocolError("too_large", f"message of {len(body)} bytes exceeds {MAX_FRAME}")
    return HEADER.pack(len(body)) + body


def decode_body(body: bytes) -> BaseModel:
    try:
        obj = cbor2.loads(body)
    except Exception as exc:  # cbor2 raises several types on malformed input
        raise ProtocolError("malformed", f"not valid CBOR: {type(exc).__name__}") from None
    if not isinstance(obj, dict):
        raise ProtocolError("malformed", "a message must be a CBOR map")
    kind = obj.get("t")
    if not isinstance(kind, str):
        raise ProtocolError("malformed", "a message needs a text field 't' (its kind)")
    if kind not in KINDS:
        raise ProtocolError("unknown_kind", f"unknown message kind {kind[:40]!r}")
    try:
        return _adapter.validate_python(obj)
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(p) for p in first["loc"][1:]) or "message"
        raise ProtocolError("invalid", f"{kind}: {where}: {first['msg']}") from None
    except (TypeError, ValueError, RecursionError) as exc:
        raise ProtocolError("invalid", f"{kind}: {type(exc).__name__}") from None


class FrameReader:
    """Splits a byte stream into frames; a too-large length is fatal (the stream cannot resync)."""

    def __init__(self, max_frame: int = MAX_FRAME):
        self.max_frame = max_frame
        self._buf = bytearray()

    def feed(self, data: bytes) -> list[bytes]:
        self._buf += data
        frames = []
        while len(self._buf) >= HEADER.size:
            (size,) = HEADER.unpack_from(self._buf)
            if size > self.max_frame:
                raise ProtocolError("too_large", f"frame of {size} bytes exceeds {self.max_frame}", fatal=True)
            if len(self._buf) < HEADER.size + size:
                break
            frames.append(bytes(self._buf[HEADER.size:HEADER.size + size]))
            del self._buf[:HEADER.size + size]
        return frames


def is_finite(*values: float) -> bool:
    return all(isinstance(v, (int, float)) and math.isfinite(v) for v in values)
