"""The robot handle's threading rule: stream callbacks run on the link's stream thread, never on
the reader that delivers drive acknowledgements, and a busy callback gets the newest value next."""

import threading
import time

from helpers import wait_for

CAMERA = "camera/front"


def test_a_blocking_stream_callback_never_delays_a_drive_acknowledgement(agent):
    link = agent.link()
    assert link.wait_online(10)
    calls, release = [], threading.Event()

    def busy(msg):  # as a fan-out stuck on a slow viewer would be
        calls.append((threading.current_thread().name, msg.seq))
        release.wait(5)

    link.subscribe(CAMERA, busy)
    assert wait_for(lambda: calls, 5)  # the callback is now blocked in its first frame
    acks = []
    for _ in range(5):
        seq = link.drive(0.0, 0.0)
        started = time.monotonic()
        ack = link.wait_ack(seq, timeout=1.0)
        assert ack is not None and ack.seq == seq
        acks.append(time.monotonic() - started)
    assert max(acks) < 0.5, acks  # the reader was never stuck behind the callback
    stuck_at = link.latest[CAMERA].seq
    assert wait_for(lambda: link.latest[CAMERA].seq > calls[0][1] + 2, 3)  # frames keep arriving meanwhile
    release.set()
    assert wait_for(lambda: len(calls) >= 2, 3)
    name, second = calls[1]
    assert "streams" in name and "streams" in calls[0][0]  # the stream thread, not the reader
    assert second >= stuck_at  # the newest value next: the frames it missed were not queued


def test_a_failing_stream_callback_does_not_stop_the_others(agent):
    link = agent.link()
    assert link.wait_online(10)
    seen = []

    def broken(msg):
        raise RuntimeError("a listener's bug")

    link.subscribe(CAMERA, broken)
    link.subscribe(CAMERA, lambda msg: seen.append(msg.seq))
    assert wait_for(lambda: len(seen) >= 3, 5)
