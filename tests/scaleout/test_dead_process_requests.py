"""A request for control made through a process that then dies (SIGKILL: it drops nothing on
the way out) leaves the shared lease once that process's heartbeat is older than the lease
timeout, while the driver on the other process keeps driving; a live process's request stays."""

import threading
import time

import pytest
from helpers import wait_for

from cluster import LEASE_TIMEOUT_S, ROBOT, call, driver_and_asker, kill

pytestmark = pytest.mark.timeout(300)  # starts the whole cluster


def test_a_dead_process_s_requests_leave_the_lease_its_driver_keeps(cluster):
    driver, _asker, _held = driver_and_asker(cluster)
    stop, failures = threading.Event(), []

    def keep_driving():  # the driver on A holds the lease: a (zero) command every 0.3 s
        seq = 0
        while not stop.is_set():
            seq += 1
            try:
                answer = call(driver, "drive", {"robot": ROBOT, "v": 0, "omega": 0, "seq": seq})
            except Exception as exc:  # noqa: BLE001 - reported below
                answer = {"error": repr(exc)}
            if isinstance(answer, dict) and answer.get("error"):
                failures.append(answer)
            time.sleep(0.3)

    thread = threading.Thread(target=keep_driving, daemon=True)
    thread.start()
    try:
        # B is alive: its heartbeat keeps op2's request well past the lease timeout
        alive_until = time.monotonic() + LEASE_TIMEOUT_S + 3
        while time.monotonic() < alive_until:
            assert cluster.state(via=cluster.a)["lease"]["requests"] == ["op2"]
            time.sleep(0.5)
        kill(cluster.b)
        killed_at = time.monotonic()
        assert wait_for(lambda: cluster.state(via=cluster.a)["lease"]["requests"] == [], LEASE_TIMEOUT_S + 15,
                        step=0.25), "the dead process's request stayed"
        gone_after = time.monotonic() - killed_at
        assert cluster.state(via=cluster.a)["lease"]["holder"] == "op1"
    finally:
        stop.set()
        thread.join(10)
    assert failures == []
    assert gone_after > 1  # it waited for the heartbeat to age, not for anything else
    assert call(driver, "release", {"robot": ROBOT})["ok"]
