"""The hand-written protocol pieces of direct writes, checked against the reference
implementations: wsproto makes and parses the WebSocket frames, python-socketio decodes the
packets."""

from __future__ import annotations

import pytest
from socketio import packet as sio_packet
from wsproto.frame_protocol import FrameProtocol

from dashboard.web.direct_emit import AckFilter, BinaryEvent


def client_frames():
    """Frames as a client sends them (masked), and which of them the filter must take."""
    fp = FrameProtocol(client=True, extensions=[])
    frames = [
        (bytes(fp.send_data("43/camera,5[true]")), True),  # an acknowledgement of a direct write
        (bytes(fp.send_data('42/camera,7["watch",{"camera":"r/c"}]')), False),  # an event
        (bytes(fp.send_data("43/camera,99[true]")), False),  # an acknowledgement python-socketio awaits
        (bytes(fp.send_data(b"\x00" * 70_000)), False),  # 64-bit length
        (bytes(fp.send_data("4" + "x" * 300)), False),  # 16-bit length
        (bytes(fp.send_data("43/camera,6[", fin=False)), False),  # a fragmented message is never taken
        (bytes(fp.ping(b"hi")), False),  # a control frame inside it
        (bytes(fp.send_data("true]", fin=True)), False),
        (bytes(fp.send_data("43/camera,6[true]")), True),
        (bytes(fp.send_data("43/teleop,5[true]")), False),  # another namespace
    ]
    return frames


@pytest.mark.parametrize("chunk", [1, 7, 4096, 10**6, "one message per read"])
def test_ack_filter_takes_only_its_acknowledgements_and_keeps_every_other_byte(chunk):
    taken = []

    def handler(rest: bytes) -> bool:
        ack_id = int(rest[:rest.index(b"[")])
        if ack_id in (5, 6):
            taken.append(ack_id)
            return True
        return False

    f = AckFilter()
    f.handlers[b"43/camera,"] = handler
    frames = client_frames()
    stream = b"".join(frame for frame, _ in frames)
    out = bytearray()
    reads = ([frame for frame, _ in frames] if isinstance(chunk, str)
             else [stream[i:i + chunk] for i in range(0, len(stream), chunk)])
    for data in reads:
        assert f.feed(data) == f.ready
        while f.ready:
            out += f.take(4096)
    assert bytes(out) == b"".join(frame for frame, take in frames if not take)
    assert taken == [5, 6]
    # what is left is what wsproto expects from a client: it parses all of it
    server = FrameProtocol(client=False, extensions=[])
    server.receive_bytes(bytes(out))
    texts = [f.payload for f in server.received_frames() if isinstance(f.payload, str)]
    assert '42/camera,7["watch",{"camera":"r/c"}]' in texts and "43/camera,99[true]" in texts


@pytest.mark.parametrize("namespace", ["/camera", "/"])
def test_binary_event_is_what_python_socketio_decodes(namespace):
    jpeg = b"\xff\xd8" + bytes(range(256)) * 120 + b"\xff\xd9"
    meta = {"camera": "r/c", "seq": 3, "stamp": 1.5, "clock_offset": -0.25, "note": 'a "quoted" \u00e9'}
    event = BinaryEvent(namespace, "frame", meta, jpeg)
    frames = FrameProtocol(client=True, extensions=[])  # a client's side parses what the server sends
    frames.receive_bytes(b"".join(bytes(b) for b in event.frames(41)))
    messages = [f.payload for f in frames.received_frames()]
    assert len(messages) == 2 and isinstance(messages[0], str) and messages[0][0] == "4"  # engine.io message
    pkt = sio_packet.Packet(encoded_packet=messages[0][1:])
    assert pkt.packet_type == sio_packet.BINARY_EVENT and pkt.namespace == (None if namespace == "/" else namespace) and pkt.id == 41
    assert pkt.add_attachment(bytes(messages[1]))  # the one attachment completes it
    assert pkt.data == ["frame", {**meta, "data": jpeg}]
    assert event.frames(41)[2] is jpeg  # the frame's bytes are sent as they are, not copied
