"""The fleet watcher's rules with links that answer as told (the real agents are in
test_fleet_api.py): nothing is asked of the agents while nobody watches, a robot that does not
answer delays only its own row, an agent's odd answer is an unknown, never a crash."""

from __future__ import annotations

import time
from contextlib import nullcontext

from packages.fleet.watcher import STATE_TIMEOUT_S, FleetWatcher


class Link:
    def __init__(self, name, answer=None, delay=0.0, online=True):
        self.name, self.address, self.online, self.description = name, f"unix:/{name}", online, {}
        self.answer = answer if answer is not None else {"safety": {"estop": False, "output": {"v": 0, "omega": 0}}}
        self.delay, self.calls = delay, []

    def call(self, method, params=None, timeout=5.0):
        self.calls.append(method)
        if self.delay:
            time.sleep(min(self.delay, timeout))
            raise TimeoutError(f"{method}: no answer")
        if method == "health":
            return {"battery": {"percentage": 55.5}}
        return self.answer

    def latency_ms(self):
        return 1.0

    def rate(self, stream):
        return None

    def age(self, stream):
        return None

    def status(self, with_pose=True):
        return {"error": "gone"}


def watcher(links, period=0.05):
    w = FleetWatcher(links=lambda: links, period_s=lambda: period, battery_every_s=lambda: 60)
    w.start(nullcontext)
    return w


def test_nobody_watching_no_agent_is_asked():
    links = [Link("a"), Link("b")]
    w = watcher(links)
    try:
        time.sleep(0.5)
        assert all(link.calls == [] for link in links)
        snap = w.snapshot()
        assert [r["name"] for r in snap["robots"]] == ["a", "b"]
        assert all("state" in link.calls and "health" in link.calls for link in links)
        assert snap["robots"][0]["battery"] == 55.5
    finally:
        w.stop()


def test_a_robot_that_does_not_answer_delays_only_its_own_row():
    slow, fine = Link("slow", delay=10), Link("fine", answer={"safety": {"estop": True, "estop_reason": "button"}})
    w = watcher([slow, fine])
    try:
        t0 = time.monotonic()
        snap = w.snapshot(wait_s=STATE_TIMEOUT_S * 4)
        assert time.monotonic() - t0 < STATE_TIMEOUT_S * 4
        rows = {r["name"]: r for r in snap["robots"]}
        assert rows["fine"]["state"] == "estop" and rows["fine"]["estop_reason"] == "button"
        assert rows["slow"]["estop"] is None and rows["slow"]["state"] == "online"
        assert [r["name"] for r in snap["robots"]] == ["fine", "slow"]  # the e-stopped first
    finally:
        w.stop()


def test_odd_answers_are_unknowns_and_offline_robots_come_first():
    odd = Link("odd", answer={"safety": {"estop": "yes", "output": {"v": "fast"}}})
    gone = Link("gone", online=False)
    w = watcher([odd, gone])
    try:
        snap = w.snapshot()
        first, second = snap["robots"]
        assert (first["name"], first["state"], first["error"], first["latency_ms"]) == ("gone", "offline", "gone", None)
        assert gone.calls == []  # an offline robot is not called
        assert (second["estop"], second["moving"], second["state"]) == (None, None, "online")
        assert snap["counts"] == {"offline": 1, "estop": 0, "online": 1}
    finally:
        w.stop()


def test_since_is_when_the_robot_changed():
    link = Link("a")
    w = watcher([link])
    try:
        before = w.snapshot()["robots"][0]["since"]
        changed = time.time()
        link.online = False
        deadline = time.time() + 5
        while (row := w.snapshot()["robots"][0])["online"] and time.time() < deadline:
            time.sleep(0.05)
        assert row["state"] == "offline" and row["since"] >= changed - 0.01 and row["since"] > before
    finally:
        w.stop()

