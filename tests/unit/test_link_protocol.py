"""The robot link codec: golden vectors both ways, bad input, and fuzzing."""

import json
import math
import re

import cbor2
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from helpers import ROOT
from robot_link.protocol import (KINDS, MAX_FRAME, Data, Drive, DriveAck, Error, FrameReader, Message, ProtocolError,
                                 decode_body, encode, to_fields)

TYPES = {kind.__struct_config__.tag: kind for kind in Message.__args__}


def golden_vectors():
    doc = (ROOT / "docs" / "robot-link.md").read_text().split("<!-- golden-vectors -->")[1]
    rows = re.findall(r"^\| `(\{.*\})` \| `([0-9a-f]+)` \|$", doc, flags=re.M)
    assert len(rows) >= 10
    return rows


@pytest.mark.parametrize("message,frame", golden_vectors())
def test_golden_vectors_both_ways(message, frame):
    fields = json.loads(message)
    if fields["t"] == "data":
        fields["payload"] = bytes.fromhex(fields["payload"])
    raw = bytes.fromhex(frame)
    decoded = decode_body(raw[4:])
    assert to_fields(decoded) == fields  # frame -> message
    assert encode(decoded).hex() == frame  # message -> frame
    assert int.from_bytes(raw[:4], "big") == len(raw) - 4


@pytest.mark.parametrize("obj,code", [
    ([1, 2], "malformed"), ({"kind": "ping"}, "malformed"), ({"t": 5}, "malformed"),
    ({"t": "launch_rockets"}, "unknown_kind"),
    ({"t": "drive", "seq": 1, "v": math.nan, "omega": 0}, "invalid"),
    ({"t": "drive", "seq": 1, "v": math.inf, "omega": 0}, "invalid"),
    ({"t": "drive", "seq": 1, "v": "fast", "omega": 0}, "invalid"),
    ({"t": "drive", "seq": 1, "v": 0.1}, "invalid"),
    ({"t": "drive", "seq": 1, "v": 0.1, "omega": 0, "boost": True}, "invalid"),
    ({"t": "ping", "id": "1", "sent": 0}, "invalid"),
])
def test_bad_messages_raise_protocol_errors(obj, code):
    with pytest.raises(ProtocolError) as info:
        decode_body(cbor2.dumps(obj))
    assert info.value.code == code and info.value.message


STRICT = [  # (message, field): each refused, as the contract says (no coercion between kinds of value)
    ({"t": "ping", "id": True, "sent": 0.0}, "id"),  # a bool is not an int
    ({"t": "ping", "id": 1.0, "sent": 0.0}, "id"),  # nor is a float
    ({"t": "ping", "id": 1, "sent": False}, "sent"),  # a bool is not a number
    ({"t": "ping", "id": 1, "sent": "1"}, "sent"),
    ({"t": "ping", "id": 1, "sent": -math.inf}, "sent"),
    ({"t": "hello", "version": 1, "token": 12345678}, "token"),  # an int is not text
    ({"t": "hello", "version": 1, "token": b"0123456789abcdef"}, "token"),  # nor are bytes
    ({"t": "hello", "version": "1", "token": "t"}, "version"),
    ({"t": "hello", "version": 1, "token": "t" * 513}, "token"),
    ({"t": "sub", "stream": "s" * 201}, "stream"),
    ({"t": "sub", "stream": "s", "window": 101}, "window"),
    ({"t": "sub", "stream": "s", "window": -1}, "window"),
    ({"t": "data", "stream": "c", "seq": 1, "stamp": 1.0, "sent": 1.0, "format": "jpeg", "payload": "/9j/"}, "payload"),
    ({"t": "data", "stream": "c", "seq": 1, "stamp": 1.0, "sent": 1.0, "format": "map", "payload": {1: 2}}, "payload"),
    ({"t": "data", "stream": "c", "seq": 1, "stamp": 1.0, "sent": 1.0, "format": "png", "payload": b""}, "format"),
    ({"t": "drive", "seq": 1, "v": 0.1, "omega": 0.0, "sent": math.nan}, "sent"),
    ({"t": "drive", "seq": 1, "v": 0.1}, "omega"),  # missing
    ({"t": "clear_estop", "now": True}, "now"),  # unknown
    ({"t": "reply", "id": 1, "error": []}, "error"),
    ({"t": "event", "name": "e", "at": 1.0, "data": None}, "data"),
    ({"t": "error", "code": "c", "message": "m" * 2001}, "message"),
]


@pytest.mark.parametrize("obj,where", STRICT)
def test_strict_types_and_bounds_name_the_field(obj, where):
    with pytest.raises(ProtocolError) as info:
        decode_body(cbor2.dumps(obj))
    assert info.value.code == "invalid"
    assert info.value.message.startswith(f"{obj['t']}: {where}: "), info.value.message
    try:
        built = TYPES[obj["t"]](**{k: v for k, v in obj.items() if k != "t"})
    except TypeError:  # a missing or unknown field: such a message cannot even be built
        return
    with pytest.raises(ProtocolError) as info:  # and a message built with a bad value is never sent
        encode(built)
    assert info.value.code == "invalid" and info.value.message.startswith(f"{obj['t']}: {where}: ")


def test_numbers_within_the_rules_are_accepted_as_floats():
    ping = decode_body(cbor2.dumps({"t": "ping", "id": 2**70, "sent": 5}))  # an int where a float goes
    assert ping.id == 2**70 and ping.sent == 5.0 and type(ping.sent) is float
    assert decode_body(cbor2.dumps({"t": "sub", "stream": "s" * 200, "window": 100})).window == 100


def test_encode_checks_and_normalises_what_it_sends():
    assert encode(Drive(seq=1, v=0, omega=-1)) == encode(Drive(seq=1, v=0.0, omega=-1.0))  # floats on the wire
    for bad in (Drive(seq=1, v=math.nan, omega=0.0), DriveAck(seq=1, v=0.0, omega=0.0, at=math.inf),
                Error(code="x", message="m" * 2001), Drive(seq="1", v=0.0, omega=0.0)):
        with pytest.raises(ProtocolError) as info:
            encode(bad)
        assert info.value.code == "invalid"


def test_drive_sent_is_on_the_wire_only_when_set():
    assert "sent" not in to_fields(Drive(seq=1, v=0.0, omega=0.0))
    assert to_fields(Drive(seq=1, v=0.0, omega=0.0, sent=2.5))["sent"] == 2.5
    assert to_fields(Error(code="c", message="m"))["ref"] is None  # other optional fields go as null
    assert decode_body(encode(Drive(seq=1, v=0.0, omega=0.0))[4:]).sent is None


def test_every_kind_is_known_and_named_by_t():
    assert len(KINDS) == 16 and "clear_estop" in KINDS
    assert decode_body(cbor2.dumps({"t": "clear_estop"})).t == "clear_estop"


def test_truncated_and_oversized_frames():
    frame = encode(Drive(seq=1, v=0.1, omega=0))
    reader = FrameReader()
    assert reader.feed(frame[:5]) == []  # waits for the rest
    assert reader.feed(frame[5:]) == [frame[4:]]
    with pytest.raises(ProtocolError) as info:
        FrameReader().feed((MAX_FRAME + 1).to_bytes(4, "big") + b"x")
    assert info.value.fatal and info.value.code == "too_large"
    with pytest.raises(ProtocolError):
        decode_body(frame[4:-3])  # truncated CBOR


def test_data_carries_jpeg_bytes_unchanged():
    jpeg = bytes(range(256)) * 100
    msg = decode_body(encode(Data(stream="c", seq=1, stamp=1.0, sent=2.0, format="jpeg", payload=jpeg))[4:])
    assert msg.payload == jpeg


@settings(max_examples=500, deadline=None)
@given(st.binary(max_size=300))
def test_fuzz_random_bytes_never_crash_the_decoder(blob):
    try:
        for body in FrameReader(max_frame=1000).feed(blob):
            decode_body(body)
        decode_body(blob)
    except ProtocolError:
        pass


cbor_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=20) | st.binary(max_size=20),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4),
    max_leaves=20)


@settings(max_examples=500, deadline=None)
@given(st.sampled_from(["hello", "ping", "drive", "data", "call", "sub", "estop", "x"]),
       st.dictionaries(st.sampled_from(["seq", "v", "omega", "id", "sent", "stream", "payload", "token",
                                         "version", "method", "params", "stamp", "format", "other"]),
                       cbor_values, max_size=8))
def test_fuzz_structured_messages_never_crash_the_decoder(kind, fields):
    try:
        decode_body(cbor2.dumps({"t": kind, **fields}))
    except ProtocolError:
        pass
