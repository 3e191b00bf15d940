"""The robot link codec: golden vectors both ways, bad input, and fuzzing."""

import json
import math
import re

import cbor2
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from helpers import ROOT
from robot_link.protocol import (MAX_FRAME, Data, Drive, FrameReader, ProtocolError, decode_body,
                                       encode)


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
    assert decoded.model_dump() == fields  # frame -> message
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
