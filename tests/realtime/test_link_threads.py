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


def test_a_stream_subscribed_for_every_value_loses_none_behind_a_busy_callback(agent):
    link = agent.link()
    assert link.wait_online(10)
    calls, release = [], threading.Event()

    def busy(msg):  # a slow consumer of every value, as a trajectory recorder under load
        calls.append(msg.seq)
        if len(calls) == 1:
            release.wait(5)

    link.subscribe(CAMERA, busy, every=True)
    assert wait_for(lambda: calls, 5)  # blocked in its first value
    first = calls[0]
    assert wait_for(lambda: link.latest[CAMERA].seq >= first + 5, 5)  # five more arrive meanwhile
    release.set()
    assert wait_for(lambda: len(calls) >= 6, 5)
    assert calls[:6] == list(range(first, first + 6))  # every one, in order: none skipped
