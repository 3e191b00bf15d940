"""Two dashboard processes behind nginx, sharing PostgreSQL and Redis (issue 18 point 3)."""

import time

import pytest
import requests
from helpers import wait_for

from cluster import ROBOT, call, driver_and_asker

pytestmark = pytest.mark.timeout(300)  # the module's first test starts the whole cluster


def test_both_processes_serve_one_database_through_nginx(cluster):
    """Users and tokens made by the command line on A's data dir work on B and on A (one
    schema, created once although both started at once on an empty database)."""
    for server in (cluster.a, cluster.b):
        route = {"dashboard_node": cluster.route_to(server)}
        resp = requests.get(cluster.url + "/api/robots", cookies=route, timeout=5,
                            headers={"Authorization": f"Bearer {cluster.tokens['op1']}"})
        assert resp.status_code == 200, resp.text
        assert resp.headers["X-Upstream"] == f"127.0.0.1:{server.port}"
        assert [r["name"] for r in resp.json()] == [ROBOT]
        unauth = requests.get(cluster.url + "/api/robots", cookies=route, timeout=5)
        assert unauth.status_code == 401


def test_a_login_through_a_is_valid_on_b(cluster):
    """Sessions are signed with the key the processes share (kept in the database)."""
    from helpers import PASSWORD, csrf_from

    browser = requests.Session()
    browser.cookies.set("dashboard_node", cluster.route_to(cluster.a))
    page = browser.get(cluster.url + "/login", timeout=10)
    resp = browser.post(cluster.url + "/login", timeout=10, allow_redirects=False,
                        data={"username": "op1", "password": PASSWORD, "csrf_token": csrf_from(page.text)})
    assert resp.status_code == 302 and resp.headers["X-Upstream"] == f"127.0.0.1:{cluster.a.port}"
    browser.cookies.set("dashboard_node", cluster.route_to(cluster.b))
    on_b = browser.get(cluster.url + "/api/robots", timeout=10)
    assert on_b.status_code == 200 and on_b.headers["X-Upstream"] == f"127.0.0.1:{cluster.b.port}"
    stranger = requests.get(cluster.url + "/api/robots", timeout=10,
                            cookies={"dashboard_node": cluster.route_to(cluster.b)})
    assert stranger.status_code == 401


def test_nginx_sticks_a_browser_to_one_process_by_its_cookie(cluster):
    """A browser without the node cookie is given one; with it, every request goes to the same
    process (Socket.IO's long-polling requests must); different cookies spread over both."""
    seen = set()
    for _ in range(12):
        browser = requests.Session()
        first = browser.get(cluster.url + "/login", timeout=5)
        assert first.status_code == 200 and browser.cookies.get("dashboard_node")
        upstreams = {browser.get(cluster.url + "/healthz", timeout=5).headers["X-Upstream"] for _ in range(5)}
        assert len(upstreams) == 1, upstreams
        assert "dashboard_node" not in browser.get(cluster.url + "/healthz", timeout=5).headers.get("Set-Cookie", "")
        seen |= upstreams
    assert seen == {f"127.0.0.1:{cluster.a.port}", f"127.0.0.1:{cluster.b.port}"}


def test_the_primary_s_packages_are_reached_from_every_browser(cluster):
    """Autolab and the IDE run in the primary process only (A); nginx sends their paths there,
    from a browser stuck to B too."""
    auth = {"Authorization": f"Bearer {cluster.tokens['viewer']}"}
    stuck_to_b = {"dashboard_node": cluster.route_to(cluster.b)}
    resp = requests.get(cluster.url + "/api/autolab/jobs", cookies=stuck_to_b, headers=auth, timeout=10)
    assert resp.status_code == 200 and resp.headers["X-Upstream"] == f"127.0.0.1:{cluster.a.port}"
    assert requests.get(cluster.b.url + "/api/autolab/jobs", headers=auth, timeout=10).status_code == 404
    assert requests.get(cluster.url + "/api/robots", cookies=stuck_to_b, headers=auth,
                        timeout=10).headers["X-Upstream"] == f"127.0.0.1:{cluster.b.port}"


def test_an_event_emitted_in_b_reaches_a_viewer_connected_to_a(cluster):
    viewer = cluster.sio("viewer", "/relay", via=cluster.a)
    shouter = cluster.sio("op2", "/relay", via=cluster.b)
    heard = []
    viewer.on("heard", heard.append, namespace="/relay")
    a_pid = call(viewer, "whoami", None, "/relay")["pid"]
    b_pid = call(shouter, "whoami", None, "/relay")["pid"]
    assert a_pid != b_pid  # two processes indeed
    answer = call(shouter, "shout", {"text": "from B"}, "/relay")
    assert answer["ok"] and answer["pid"] == b_pid
    assert wait_for(lambda: heard, 10), "the viewer on A never received B's event"
    assert heard[0] == {"text": "from B", "pid": b_pid}
    assert viewer.transport() == "websocket"  # polling, then the upgrade, both through nginx to A


def test_a_drive_page_on_a_sees_a_driver_who_took_control_via_b(cluster):
    viewer = cluster.sio("viewer", "/teleop", via=cluster.a)
    states = []
    viewer.on("state", states.append, namespace="/teleop")
    assert call(viewer, "join", {"robot": ROBOT})["state"]["lease"]["holder"] is None
    driver = cluster.sio("op2", "/teleop", via=cluster.b)
    assert call(driver, "acquire", {"robot": ROBOT})["ok"]
    try:
        assert wait_for(lambda: any(s["lease"]["holder"] == "op2" for s in list(states)), 10), \
            "the page on A never showed B's driver"
        seen = next(s for s in states if s["lease"]["holder"] == "op2")
        assert seen["lease"]["yours"] is False and seen["robot"] == ROBOT
    finally:
        assert call(driver, "release", {"robot": ROBOT})["ok"]
    assert wait_for(lambda: states[-1]["lease"]["holder"] is None, 10)


def test_a_lease_taken_via_a_blocks_a_driver_on_b(cluster):
    driver, other, held = driver_and_asker(cluster)
    assert "op1 is driving" in held["error"]["message"]
    refused = call(other, "drive", {"robot": ROBOT, "v": 0.3, "omega": 0, "seq": 1})
    assert refused["error"]["code"] == "not_driver"
    state_b = cluster.state(via=cluster.b)
    assert state_b["lease"]["holder"] == "op1" and state_b["lease"]["requests"] == ["op2"]
    # the driver on A drives; B's refused commands never reach the robot
    seq = 0
    deadline = time.monotonic() + 15
    moving = False
    while time.monotonic() < deadline and not moving:
        seq += 1
        call(driver, "drive", {"robot": ROBOT, "v": 0.2, "omega": 0, "seq": seq})
        moving = ((cluster.state(via=cluster.b)["measured"] or {}).get("v") or 0) > 0.05
        time.sleep(0.1)
    assert moving, "the robot never moved for the driver on A"
    assert call(other, "drive", {"robot": ROBOT, "v": -0.3, "omega": 0, "seq": 2})["error"]["code"] == "not_driver"
    # released via A: B may take it now
    assert call(driver, "release", {"robot": ROBOT})["ok"]
    assert call(other, "acquire", {"robot": ROBOT})["ok"]
    assert call(driver, "acquire", {"robot": ROBOT})["error"]["code"] == "lease_held"
    assert call(other, "release", {"robot": ROBOT})["ok"]


def test_a_token_revoked_elsewhere_is_refused_at_once_on_a(cluster):
    """A process reuses a resolved principal while the database is unchanged (PostgreSQL: its
    snapshot): a revocation committed by anyone else must end that reuse at once."""
    from helpers import PASSWORD, cli

    from dashboard.auth import tokens
    from dashboard.storage import Database

    added = cli("users", "add", "temp", "--role", "viewer", data_dir=cluster.a.data_dir, input=PASSWORD + "\n")
    assert added.returncode == 0, added.stderr
    token = cli("tokens", "create", "--user", "temp", data_dir=cluster.a.data_dir).stdout.strip().splitlines()[-1]
    cluster.tokens["temp"] = token
    client = cluster.sio("temp", "/relay", via=cluster.a)
    for _ in range(5):  # resolved, then reused while nothing changes
        assert call(client, "whoami", None, "/relay")["ok"]
    db = Database(cluster.database_url)  # another process's write, well inside the 1 s reuse
    try:
        tokens.revoke(db, token.split("_")[1])
    finally:
        db.dispose()
    try:
        answer = call(client, "whoami", None, "/relay")
    except Exception:  # disconnected: refused as well
        return
    assert answer["ok"] is False, answer


def test_a_setting_an_admin_saves_through_a_is_served_by_b(cluster):
    """Package settings and switches saved on the admin pages live in PostgreSQL: B, which has
    its own data dir and settings file, serves A's change within a poll of the database."""
    from helpers import PASSWORD, cli

    from dashboard.cms.registry import SETTINGS_POLL_S

    added = cli("users", "add", "boss", "--role", "admin", data_dir=cluster.a.data_dir, input=PASSWORD + "\n")
    assert added.returncode == 0, added.stderr
    admin = {"Authorization": "Bearer " + cli("tokens", "create", "--user", "boss", data_dir=cluster.a.data_dir)
             .stdout.strip().splitlines()[-1]}
    viewer = {"Authorization": f"Bearer {cluster.tokens['viewer']}"}
    via_a, via_b = ({"dashboard_node": cluster.route_to(s)} for s in (cluster.a, cluster.b))
    within = 10 * SETTINGS_POLL_S + 5  # generous on a loaded machine; one poll by design

    def on_b(path, headers):
        resp = requests.get(cluster.url + path, cookies=via_b, headers=headers, timeout=10)
        assert resp.headers["X-Upstream"] == f"127.0.0.1:{cluster.b.port}"
        return resp

    before = requests.get(cluster.url + "/api/core/settings/core", cookies=via_a, headers=admin, timeout=10)
    assert before.status_code == 200, before.text
    values = before.json()["values"]
    assert values["site_name"] != "Course lab 7" and "Course lab 7" not in on_b("/login", {}).text
    saved = requests.put(cluster.url + "/api/core/settings/core", cookies=via_a, headers=admin, timeout=10,
                         json={**values, "site_name": "Course lab 7"})
    assert saved.status_code == 200 and saved.headers["X-Upstream"] == f"127.0.0.1:{cluster.a.port}", saved.text
    try:
        assert wait_for(lambda: "Course lab 7" in on_b("/login", {}).text, within), "B never showed A's site name"
        assert on_b("/api/core/settings/core", admin).json()["values"]["site_name"] == "Course lab 7"
        assert on_b("/api/fleet/robots", viewer).status_code == 200
        off = requests.post(cluster.url + "/api/core/packages/fleet/disable", cookies=via_a, headers=admin, timeout=10)
        assert off.status_code == 200 and off.json()["state"] == "disabled", off.text
        assert wait_for(lambda: on_b("/api/fleet/robots", viewer).status_code == 404, within), \
            "B still serves a package disabled through A"
    finally:
        requests.post(cluster.url + "/api/core/packages/fleet/enable", cookies=via_a, headers=admin, timeout=10)
        requests.put(cluster.url + "/api/core/settings/core", cookies=via_a, headers=admin, timeout=10, json=values)
    assert wait_for(lambda: on_b("/api/fleet/robots", viewer).status_code == 200, within)
    assert not (cluster.a.data_dir / "settings.toml").read_text().count("Course lab")  # no file was written
