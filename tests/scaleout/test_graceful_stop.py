"""Stopping one of two dashboard processes the ordinary way (SIGTERM, as systemd and docker
stop do): its robots stop, the leases its connections held are free at once, the other serves."""

import signal
import time

import pytest
import requests
from helpers import wait_for

from cluster import ROBOT, call, speed

pytestmark = pytest.mark.timeout(300)


def test_sigterm_to_a_frees_its_lease_at_once_and_b_drives(cluster):
    driver = cluster.sio("op1", "/teleop", via=cluster.a)
    assert call(driver, "acquire", {"robot": ROBOT})["ok"]
    seq = 0

    def moving():
        nonlocal seq
        seq += 1
        call(driver, "drive", {"robot": ROBOT, "v": 0.2, "omega": 0, "seq": seq})
        return speed(cluster) > 0.05

    assert wait_for(moving, 15, step=0.1), "the robot never moved"
    shell_on_b = cluster.sio("viewer", "/", via=cluster.b)  # the status bar of a page served by B
    statuses = []
    shell_on_b.on("robots", statuses.append, namespace="/")
    cluster.a.proc.send_signal(signal.SIGTERM)
    assert cluster.a.proc.wait(timeout=20) is not None
    assert wait_for(lambda: speed(cluster) == 0.0, 5), "the robot A drove did not stop"
    assert cluster.state(via=cluster.b)["lease"]["holder"] is None  # freed on the way out, not lapsed
    # A's links closing is A's news: B's pages, whose links stay up, are not told the robot is offline
    assert all(r["status"] == "online" for status in statuses for r in status), statuses
    other = cluster.sio("op2", "/teleop", via=cluster.b)
    assert call(other, "acquire", {"robot": ROBOT})["ok"]
    resp = requests.get(cluster.url + "/healthz", cookies={"dashboard_node": cluster.route_to(cluster.b)}, timeout=10)
    assert resp.status_code == 200
    assert call(other, "release", {"robot": ROBOT})["ok"]
