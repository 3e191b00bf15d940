"""GET /api/fleet/robots against twenty real sim robots on a real dashboard (gunicorn): every
robot listed with its state, an e-stopped one flagged and sorted first, a killed one offline
within a bound, the permissions, the links a viewer may follow, one shared snapshot."""

from __future__ import annotations

import time

import requests
from fleet_support import LONER, ROBOTS

ONLINE_BOUND_S = 60  # twenty robots linking up on a loaded machine
CHANGE_BOUND_S = 15  # a change shows within the snapshot period (1 s) plus generous slack


def all_online(robots):
    return sorted(robots) == ROBOTS and all(r["state"] == "online" and r["battery"] is not None
                                            and r["estop"] is False for r in robots.values())


def test_twenty_robots_are_listed_online_with_their_state(fleet):
    robots = fleet.wait_until(all_online, "all 20 robots online, e-stop released, battery read", ONLINE_BOUND_S)
    snapshot = fleet.snapshot()
    assert snapshot["counts"] == {"offline": 0, "estop": 0, "online": 20}
    assert [r["name"] for r in snapshot["robots"]] == ROBOTS  # all online: by name
    for name, robot in robots.items():
        assert 0 <= robot["battery"] <= 100, robot
        assert robot["latency_ms"] is not None and robot["latency_ms"] >= 0, robot
        assert robot["error"] is None and robot["moving"] is False, robot
        assert robot["camera"]["id"] == f"{name}/front" and robot["camera"]["fps"] is None  # nobody watches it
        assert robot["since"] <= snapshot["generated_at"]


def test_an_estopped_robot_is_flagged_and_sorted_first(fleet):
    fleet.wait_until(all_online, "all 20 robots online", ONLINE_BOUND_S)
    link = fleet.link("fleetbot7")
    try:
        link.estop("fleet test: button pressed")
        robots = fleet.wait_until(lambda rs: rs["fleetbot7"]["state"] == "estop", "fleetbot7 e-stopped", CHANGE_BOUND_S)
        assert robots["fleetbot7"]["estop"] is True and robots["fleetbot7"]["online"] is True
        assert robots["fleetbot7"]["estop_reason"] == "fleet test: button pressed"
        snapshot = fleet.snapshot()
        assert snapshot["robots"][0]["name"] == "fleetbot7"
        assert snapshot["counts"]["estop"] == 1
        assert all(r["state"] == "online" for r in snapshot["robots"][1:])
    finally:
        link.clear_estop()
        link.stop()
    fleet.wait_until(lambda rs: rs["fleetbot7"]["state"] == "online", "fleetbot7 released", CHANGE_BOUND_S)


def test_permissions(fleet):
    url = fleet.url + "/api/fleet/robots"
    anonymous = requests.get(url, timeout=30)
    assert anonymous.status_code == 401 and anonymous.json()["error"]["code"] == "unauthenticated"
    guest = requests.get(url, timeout=30, headers={"Authorization": f"Bearer {fleet.tokens['guest']}"})
    assert guest.status_code == 403
    page = requests.get(fleet.url + "/fleet/fleet", timeout=30, headers={"Authorization": f"Bearer {fleet.tokens['guest']}"})
    assert page.status_code == 403
    for user in ("val", "ops", "root", "fleetonly"):
        assert len(fleet.snapshot(user)["robots"]) == 20


def test_links_only_to_what_the_viewer_may_open(fleet):
    viewer = fleet.robots("val")["fleetbot3"]["urls"]
    assert viewer == {"drive": "/teleop/drive?robot=fleetbot3", "camera": "/api/camera/fleetbot3/front/mjpeg"}
    assert requests.get(fleet.url + viewer["drive"], timeout=30,
                        headers={"Authorization": f"Bearer {fleet.tokens['val']}"}).status_code == 200
    only = fleet.robots("fleetonly")["fleetbot3"]["urls"]  # no teleop.view, no camera.view: no links
    assert only == {"drive": None, "camera": None}


def test_one_snapshot_is_shared_and_revalidated(fleet):
    headers = {"Authorization": f"Bearer {fleet.tokens['val']}"}
    first = requests.get(fleet.url + "/api/fleet/robots", timeout=30, headers=headers)
    etag = first.headers["ETag"]
    again = requests.get(fleet.url + "/api/fleet/robots", timeout=30, headers={**headers, "If-None-Match": etag})
    if again.status_code == 200:  # a new period began in between: a newer snapshot
        assert again.json()["seq"] > first.json()["seq"]
    else:
        assert again.status_code == 304 and again.content == b""
    time.sleep(2.5)
    later = fleet.snapshot()
    assert later["seq"] > first.json()["seq"]  # it is remade every period while watched
    assert time.time() - later["generated_at"] < 10


def test_a_killed_robot_goes_offline_within_a_bound(fleet):
    fleet.wait_until(lambda rs: rs[LONER]["state"] == "online", "the loner online", ONLINE_BOUND_S)
    killed_at = time.time()
    fleet.loner.proc.kill()  # SIGKILL: no goodbye on the link
    fleet.loner.proc.wait(timeout=30)
    robots = fleet.wait_until(lambda rs: rs[LONER]["state"] == "offline", "the killed robot offline", CHANGE_BOUND_S)
    seen = time.time() - killed_at
    loner = robots[LONER]
    assert loner["online"] is False and loner["latency_ms"] is None and loner["moving"] is None
    assert loner["since"] >= killed_at - 1 and loner["error"], loner
    assert loner["urls"]["camera"] is None and loner["urls"]["drive"]  # no stream to open; its page still is
    snapshot = fleet.snapshot()
    assert snapshot["robots"][0]["name"] == LONER and snapshot["counts"]["offline"] == 1
    assert sum(r["state"] == "online" for r in snapshot["robots"]) == 19  # the lab goes on
    assert seen < CHANGE_BOUND_S


def test_the_route_is_in_the_openapi_document(fleet):
    doc = requests.get(fleet.url + "/api/openapi.json", timeout=30,
                       headers={"Authorization": f"Bearer {fleet.tokens['val']}"}).json()
    op = doc["paths"]["/api/fleet/robots"]["get"]
    schema = op["responses"]["200"]["content"]["application/json"]["schema"]
    name = schema["$ref"].rsplit("/", 1)[-1]
    assert {"seq", "generated_at", "counts", "robots"} <= set(doc["components"]["schemas"][name]["properties"])
