"""RobotLink's subscriptions against a real robot-agent: a stream keeps coming while anyone still
needs it (a callback, a plain subscribe(stream) as the teleop and camera packages make, an
on-demand reader), and stops once nobody does."""

import time

import pytest
from helpers import wait_for
from servers import AgentProcess

from dashboard.robots.link import RobotLink

STREAM = "telemetry"  # 20 Hz from the sim, only while someone subscribes


@pytest.fixture
def link(tmp_path):
    proc = AgentProcess(tmp_path / "agent", robot="subbot")
    link = RobotLink(proc.address, proc.token, "test").start()
    assert link.wait_online(10)
    yield link
    link.stop()
    proc.stop()


def flowing(link, seconds=1.5) -> bool:
    """Whether a value newer than the current one arrives within ``seconds``."""
    current = link.latest.get(STREAM)
    return link.wait_newer(STREAM, current.seq if current else -1, seconds) is not None


def stopped(link) -> bool:
    time.sleep(0.5)  # what was on its way when the unsubscribe left
    current = link.latest.get(STREAM)
    return link.wait_newer(STREAM, current.seq if current else -1, 1.0) is None


def test_removing_the_last_callback_keeps_a_plain_subscription(link):
    calls = []
    link.subscribe(STREAM)  # as teleop does: the dashboard must keep seeing it
    link.subscribe(STREAM, calls.append)  # as a recording does, for a while
    assert flowing(link) and wait_for(lambda: calls, 3)  # callbacks run on the stream thread
    link.unsubscribe(STREAM, calls.append)
    assert flowing(link), "the plain subscriber lost the stream with the callback"
    time.sleep(0.2)  # a value already handed to the stream thread
    seen = len(calls)
    assert flowing(link) and flowing(link) and len(calls) == seen  # the removed callback is not called again
    link.unsubscribe(STREAM)  # the plain subscription ends too: nobody needs it now
    assert stopped(link)


def test_ending_the_plain_subscription_keeps_the_callbacks(link):
    calls = []
    link.subscribe(STREAM, calls.append)
    link.subscribe(STREAM)
    link.unsubscribe(STREAM)
    before = len(calls)
    assert flowing(link) and wait_for(lambda: len(calls) > before, 3)
    link.unsubscribe(STREAM, calls.append)
    assert stopped(link)


def test_an_on_demand_reader_keeps_the_stream_after_a_callback_leaves(link):
    calls = []
    assert link.wanted(STREAM, wait_s=3) is not None  # a page reading telemetry
    link.subscribe(STREAM, calls.append)
    link.unsubscribe(STREAM, calls.append)
    assert flowing(link), "the on-demand reader lost the stream with the callback"


def test_one_of_two_callbacks_leaving_keeps_the_other(link):
    first, second = [], []
    link.subscribe(STREAM, first.append)
    link.subscribe(STREAM, second.append)
    link.unsubscribe(STREAM, first.append)
    before = len(second)
    assert flowing(link) and wait_for(lambda: len(second) > before, 3)
    link.unsubscribe(STREAM, second.append)
    assert stopped(link)
