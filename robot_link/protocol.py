"""Robot link protocol, version 1 (docs/robot-link.md is the normative description).

A frame is a 4-byte big-endian length followed by that many bytes of one CBOR map. Each map
has a kind ``t``; the models below define every kind. Decoding never raises anything but
``ProtocolError``: a bad frame is answered with an error, it never crashes a peer.
"""

from __future__ import annotations

import math
import re
import struct
import sys
from typing import Annotated, Any, Literal

import cbor2
import msgspec
from msgspec import Meta, Struct, field

VERSION = 1
MAX_FRAME = 4 * 1024 * 1024  # a 640x480 JPEG is ~30 KB; this bounds memory per message
HEADER = struct.Struct(">I")


class ProtocolError(Exception):
    def __init__(self, code: str, message: str, fatal: bool = False):
        super().__init__(message)
        self.code, self.message, self.fatal = code, message, fatal


class _Msg(Struct, tag_field="t", forbid_unknown_fields=True):
    """A message; its kind ``t`` is the struct's tag. Structs do not check their fields when
    built: ``encode`` does (strictly, as ``decode_body``), so a bad message is never sent."""

    @property
    def t(self) -> str:
        return self.__struct_config__.tag


# NaN fails every comparison and the infinities lie beyond the largest float: bounds refuse all three
_LARGEST = sys.float_info.max
Finite = Annotated[float, Meta(ge=-_LARGEST, le=_LARGEST)]
Name = Annotated[str, Meta(max_length=200)]


class Hello(_Msg, tag="hello"):
    version: int
    token: Annotated[str, Meta(max_length=512)]
    client: Name = ""


class Welcome(_Msg, tag="welcome"):
    robot: dict[str, Any]
    version: int = VERSION


class Ping(_Msg, tag="ping"):
    id: int
    sent: Finite


class Pong(_Msg, tag="pong"):
    id: int
    sent: Finite
    agent_time: Finite


class Call(_Msg, tag="call"):
    id: int
    method: Name
    params: dict[str, Any] = field(default_factory=dict)


class Reply(_Msg, tag="reply"):
    id: int
    result: Any = None
    error: dict[str, Any] | None = None


class Subscribe(_Msg, tag="sub"):
    """``window`` > 0: at most that many frames of this stream are in flight until the client
    acknowledges them (``ack``), so a slow client always gets the newest frame next."""

    stream: Name
    window: Annotated[int, Meta(ge=0, le=100)] = 0


class Ack(_Msg, tag="ack"):
    stream: Name
    seq: int


class Unsubscribe(_Msg, tag="unsub"):
    stream: Name


class Data(_Msg, tag="data"):
    """One value of a stream: a camera frame (``format`` "jpeg", ``payload`` the original bytes)
    or telemetry (``format`` "map", ``payload`` a map)."""

    stream: Name
    seq: int
    stamp: Finite  # capture time (agent clock, UNIX seconds)
    sent: Finite  # when the agent handed it to the link
    format: Literal["jpeg", "map"]
    payload: bytes | dict[str, Any]


class Drive(_Msg, tag="drive", omit_defaults=True):  # omit_defaults: no ``sent`` when it is None
    """Velocity command: ``v`` forward m/s, ``omega`` rad/s (counter-clockwise)."""

    seq: int
    v: Finite
    omega: Finite
    # When the client sent it, on the agent's clock (UNIX s; the client's clock plus its estimate
    # of the offset, from pings). A moving command older than the agent's deadman is not applied.
    sent: Finite | None = None


class DriveAck(_Msg, tag="drive_ack"):
    seq: int
    v: Finite  # what was applied after validation, clamping and limits
    omega: Finite
    at: Finite
    held: str | None = None  # why the command was not applied (e-stop, another driver, ...)


class EStop(_Msg, tag="estop"):
    reason: Annotated[str, Meta(max_length=200)] = ""


class ClearEStop(_Msg, tag="clear_estop"):
    pass


class Event(_Msg, tag="event"):
    name: Name
    at: Finite
    data: dict[str, Any] = field(default_factory=dict)


class Error(_Msg, tag="error"):
    code: Name
    message: Annotated[str, Meta(max_length=2000)]
    ref: int | None = None


Message = (Hello | Welcome | Ping | Pong | Call | Reply | Subscribe | Ack | Unsubscribe | Data | Drive | DriveAck
           | EStop | ClearEStop | Event | Error)
_BY_KIND = {m.__struct_config__.tag: m for m in Message.__args__}
KINDS = set(_BY_KIND)
# Strict: no int for text, no bool for a number, no float for an int. CBOR has byte strings, so
# a bytes field takes only those (not base64 text, which convert would otherwise decode).
_STRICT = {"strict": True, "builtin_types": (bytes,)}
_OMITTED: dict[type, tuple[tuple[str, Any], ...]] = {}  # struct type -> (field, default) left out when equal


def to_fields(msg: _Msg) -> dict[str, Any]:
    """The map a message is sent as: its kind ``t`` and its fields (``Drive.sent`` only when set)."""
    fields = msgspec.structs.asdict(msg)
    cls = type(msg)
    if cls.__struct_config__.omit_defaults:
        if cls not in _OMITTED:
            _OMITTED[cls] = tuple((f.name, f.default) for f in msgspec.structs.fields(cls)
                                  if f.default is not msgspec.NODEFAULT)
        for name, default in _OMITTED[cls]:
            if fields[name] == default:
                del fields[name]
    fields["t"] = cls.__struct_config__.tag
    return fields


def encode(msg: _Msg) -> bytes:
    """One frame: length + canonical CBOR (canonical so that golden vectors are stable). The
    message is checked as its receiver will check it (``ProtocolError`` "invalid" if it is not
    valid) and sent as checked (an int given for a float field goes as a float)."""
    checked = _convert(to_fields(msg), type(msg), msg.t)
    body = cbor2.dumps(to_fields(checked), canonical=True)
    if len(body) > MAX_FRAME:
        raise ProtocolError("too_large", f"message of {len(body)} bytes exceeds {MAX_FRAME}")
    return HEADER.pack(len(body)) + body


def decode_body(body: bytes) -> _Msg:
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
    return _convert(obj, _BY_KIND[kind], kind)  # one struct: msgspec caches its checks (not a union's)


def _convert(obj: dict, into: Any, kind: str) -> _Msg:
    try:
        return msgspec.convert(obj, into, **_STRICT)
    except msgspec.ValidationError as exc:
        where, msg = _explain(str(exc))
        raise ProtocolError("invalid", f"{kind}: {where}: {msg}") from None
    except (TypeError, ValueError, RecursionError) as exc:
        raise ProtocolError("invalid", f"{kind}: {type(exc).__name__}") from None


def _explain(text: str) -> tuple[str, str]:
    """(where, what) of a msgspec validation error, "Expected `int`, got `str` - at `$.id`".
    msgspec gives the path only in its text (pinned to one line in pyproject.toml; if the text
    changes, the error still says all of it as "message", and tests/unit/test_link_protocol.py
    fails on the field names it expects)."""
    msg, _, at = text.partition(" - at `")
    key = at.startswith("key` in `")  # a map's key, not its value, is wrong
    where = at.removeprefix("key` in `").rstrip("`").removeprefix("$").removeprefix(".") or "message"
    if repr(_LARGEST) in msg:  # the bounds of Finite
        msg = "Expected a finite number"
    named = re.fullmatch(r"Object (missing required|contains unknown) field `(.*)`", msg)
    if named:  # name the field itself, as for a wrong value
        where = f"{where}.{named[2]}" if where != "message" else named[2]
        msg = "required field missing" if named[1] == "missing required" else "unknown field"
    return where, f"{msg} (a key)" if key else msg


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
