"""Teleop's rules as plain services with a fake clock: the lease (one connection drives), and the
order in which a connection's drive commands and stops reach a robot."""

from __future__ import annotations

import importlib.util
import sys

import pytest
from helpers import ROOT

from robot_link.ratelimit import TokenBucket


def _load(name: str):
    spec = importlib.util.spec_from_file_location(f"teleop_{name}", ROOT / "packages" / "teleop" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


lease = _load("lease")
connections = _load("connections")


class FakeClock:
    def __init__(self):
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


@pytest.fixture
def clock():
    return FakeClock()


@pytest.fixture
def leases(clock):
    return lease.Leases(exists=lambda robot: robot == "bot", timeout_s=lambda: 30.0, clock=clock,
                        wall_clock=lambda: 5.0)


def test_a_lease_belongs_to_a_connection_not_to_a_user_name(leases):
    leases.acquire("bot", "ada", "tab-1")
    assert leases.holds("bot", "tab-1") and not leases.holds("bot", "tab-2")
    assert not leases.touch("bot", "tab-2")  # ada's other tab cannot drive
    with pytest.raises(lease.LeaseHeld):
        leases.acquire("bot", "ada", "tab-2")  # it asks, like anyone else
    assert leases.view("bot") == {"holder": "ada", "since": 5.0, "requests": ["ada"]}
    assert leases.view("bot", "tab-1")["yours"] and not leases.view("bot", "tab-2")["yours"]
    assert leases.dropped("tab-1") == ["bot"]  # the driving tab closed: the lease is free
    assert leases.view("bot")["holder"] is None
    assert leases.dropped("tab-2") == [] and leases.view("bot")["requests"] == []


def test_a_lease_lapses_after_the_timeout_without_commands(leases, clock):
    leases.acquire("bot", "ada", "a")
    clock.now += 29
    assert leases.touch("bot", "a")  # a command refreshes it
    clock.now += 29
    assert leases.holds("bot", "a")
    clock.now += 2  # 31 s since the last command
    assert not leases.holds("bot", "a") and leases.view("bot")["holder"] is None
    assert not leases.touch("bot", "a")
    leases.acquire("bot", "bob", "b")  # free for anyone
    assert leases.holds("bot", "b")


def test_a_grant_goes_only_to_a_connection_that_asked(leases):
    leases.acquire("bot", "ada", "a")
    with pytest.raises(lease.NotAllowed, match="has not asked"):
        leases.grant("bot", "a", "bob", may_override=False)
    with pytest.raises(lease.NotAllowed, match="has not asked"):
        leases.grant("bot", "a", "nobody-by-that-name", may_override=True)  # not even with the override
    assert leases.holds("bot", "a") and leases.view("bot")["holder"] == "ada"
    with pytest.raises(lease.LeaseHeld):
        leases.acquire("bot", "bob", "b")
    with pytest.raises(lease.NotAllowed, match="only the driver"):
        leases.grant("bot", "c", "bob", may_override=False)  # a third connection is not the driver
    leases.grant("bot", "a", "bob", may_override=False)
    assert leases.holds("bot", "b") and not leases.holds("bot", "a")
    assert leases.view("bot")["requests"] == []


def test_take_over_and_release(leases):
    leases.acquire("bot", "ada", "a")
    assert leases.take_over("bot", "olga", "o") == "ada"
    assert leases.holds("bot", "o") and not leases.touch("bot", "a")
    assert not leases.release("bot", "a")  # not the holder: nothing happens
    assert leases.release("bot", "o") and leases.view("bot")["holder"] is None


def test_no_lease_is_made_for_a_robot_that_does_not_exist(leases):
    for call in (lambda: leases.view("ghost"), lambda: leases.acquire("ghost", "ada", "a"),
                 lambda: leases.touch("ghost", "a"), lambda: leases.take_over("ghost", "ada", "a")):
        with pytest.raises(lease.NoSuchRobot):
            call()
    assert leases.dropped("a") == []
    leases.acquire("bot", "ada", "a")
    assert leases.dropped("a") == ["bot"]  # the only lease there is


def test_token_bucket_with_a_fake_clock(clock):
    bucket = TokenBucket(rate=10, burst=5, clock=clock)
    assert [bucket.take() for _ in range(6)] == [True] * 5 + [False]
    clock.now += 0.1  # one token back
    assert bucket.take() and not bucket.take()
    clock.now += 100  # never more than the burst
    assert sum(bucket.take() for _ in range(10)) == 5


def test_drive_commands_go_in_order_and_a_stop_is_a_barrier(clock):
    conns = connections.Connections(command_rate=lambda: 30, input_rate=lambda: 80, clock=clock)
    conn = conns.open("a")
    sent = []
    drive = lambda seq: conns.drive("bot", conn, seq, lambda: True, lambda: sent.append(seq) or seq)  # noqa: E731
    assert drive(2) == 2
    assert drive(1) is None  # handled after a newer one: superseded, never sent
    conns.stop("bot", lambda: sent.append("stop"), conn, seq=5)
    assert drive(4) is None and drive(5) is None  # sent before the stop, handled after it
    assert drive(6) == 6
    assert conns.drive("bot", conn, 7, lambda: False, lambda: sent.append(7)) is None  # no longer the driver
    conns.stop("bot", lambda: sent.append("stop"), conn, close=True)
    assert drive(100) is None  # closed: nothing more
    assert sent == [2, "stop", 6, "stop"]
    assert conns.close("a") is conn and conns.close("a") is None


def test_a_connection_is_bounded_in_commands_and_in_events(clock):
    conn = connections.Connections(command_rate=lambda: 30, input_rate=lambda: 80, clock=clock).open("a")
    assert sum(conn.commands.take() for _ in range(100)) == 30  # one second's worth at once
    assert sum(conn.inputs.take() for _ in range(1000)) == 160  # two seconds' worth, then it floods
    clock.now += 1
    assert sum(conn.commands.take() for _ in range(100)) == 30


def test_with_hand_on_the_first_who_asked_drives_when_the_driver_releases_or_leaves(clock):
    queue = lease.Leases(exists=lambda robot: robot == "bot", timeout_s=lambda: 30.0, clock=clock,
                         wall_clock=lambda: 5.0, hand_on=lambda: True)
    queue.acquire("bot", "ada", "a")
    for user, tab in (("bob", "b"), ("cy", "c")):
        with pytest.raises(lease.LeaseHeld):
            queue.acquire("bot", user, tab)
    assert queue.release("bot", "a")
    assert queue.holds("bot", "b") and queue.view("bot") == {"holder": "bob", "since": 5.0, "requests": ["cy"]}
    assert queue.dropped("b") == ["bot"]  # bob's tab closed: cy is next
    assert queue.holds("bot", "c") and queue.view("bot")["requests"] == []
    assert queue.release("bot", "c") and queue.view("bot")["holder"] is None  # nobody waits: free


def test_without_hand_on_a_released_lease_stays_free_with_its_requests(leases):
    leases.acquire("bot", "ada", "a")
    with pytest.raises(lease.LeaseHeld):
        leases.acquire("bot", "bob", "b")
    assert leases.release("bot", "a")
    assert leases.view("bot") == {"holder": None, "since": None, "requests": ["bob"]}
