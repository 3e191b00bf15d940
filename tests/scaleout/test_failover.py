"""Killing one of two dashboard processes behind nginx (issue 18 point 3): the other keeps
serving through the same address, and the robot the dead one was driving stops."""

import threading
import time

import pytest
import requests
from helpers import wait_for

from cluster import LEASE_TIMEOUT_S, ROBOT, call, kill, speed

pytestmark = pytest.mark.timeout(300)  # starts the whole cluster, waits out a lease


def test_killing_a_leaves_b_serving_and_a_s_robot_stops(cluster):
    route_a = cluster.route_to(cluster.a)
    driver = cluster.sio("op1", "/teleop", via=cluster.a)
    assert call(driver, "acquire", {"robot": ROBOT})["ok"]
    stop = threading.Event()

    def drive():  # a driver holding the stick forward, 10 commands a second, through A
        seq = 0
        while not stop.is_set():
            seq += 1
            try:
                driver.emit("drive", {"robot": ROBOT, "v": 0.2, "omega": 0, "seq": seq}, namespace="/teleop")
            except Exception:
                return  # A is gone
            time.sleep(0.1)

    thread = threading.Thread(target=drive, daemon=True)
    thread.start()
    try:
        assert wait_for(lambda: speed(cluster) > 0.05, 15), "the robot never moved"
        kill(cluster.a)
        killed_at = time.monotonic()
        # the agent stops the robot when A's link closes (its deadman would within 0.5 s anyway)
        assert wait_for(lambda: speed(cluster) == 0.0, 5), "the robot A drove did not stop"
        stopped_after = time.monotonic() - killed_at
    finally:
        stop.set()
        thread.join(5)
    assert stopped_after < 5
    # the same address still serves, A's clients included (nginx passes them to B)
    for _ in range(5):
        resp = requests.get(cluster.url + "/healthz", cookies={"dashboard_node": route_a}, timeout=10)
        assert resp.status_code == 200
        assert resp.headers["X-Upstream"].split(", ")[-1] == f"127.0.0.1:{cluster.b.port}"
    viewer = cluster.sio("viewer", "/teleop", via=cluster.b)
    assert call(viewer, "join", {"robot": ROBOT})["ok"]
    # the dead process's lease is in the database: it lapses after the timeout, then B drives
    other = cluster.sio("op2", "/teleop", via=cluster.b)
    first = call(other, "acquire", {"robot": ROBOT})
    if not first["ok"]:
        assert first["error"]["code"] == "lease_held"
        assert wait_for(lambda: call(other, "acquire", {"robot": ROBOT})["ok"], LEASE_TIMEOUT_S + 10, step=0.5)
    seq = 0

    def moves():
        nonlocal seq
        seq += 1
        call(other, "drive", {"robot": ROBOT, "v": 0.2, "omega": 0, "seq": seq})
        return speed(cluster) > 0.05

    assert wait_for(moves, 15, step=0.1), "B's driver could not drive after A died"
    assert call(other, "release", {"robot": ROBOT})["ok"]
