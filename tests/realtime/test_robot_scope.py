"""A principal with a robot scope (issue 19: a course learner and their own robot) against a real
app linked to two real simulated agents: the robot outside its scope is "not found" for the
camera (snapshot, MJPEG, Socket.IO), teleop (state, Socket.IO join, acquire, drive) and the robot
list, and the shell's status bar and its online/offline push never name it; a robot attached
while running (``dashboard.api.attach_robot``) is seen by unscoped principals only until the
scope names it."""

from __future__ import annotations

import pytest
from helpers import PASSWORD, wait_for
from servers import AgentProcess

from dashboard.auth import tokens, users

ALPHA, BETA, GAMMA = "alpha", "beta", "gamma"


@pytest.fixture
def two_robots(tmp_path, make_app):
    first = AgentProcess(tmp_path / "a", robot=ALPHA)
    # the second robot shares the first one's link token: one robot_token_file for both
    second = AgentProcess(tmp_path / "b", "--token-file", str(first.token_file), robot=BETA)
    try:
        app = make_app(robots=[first.address, second.address], robot_token_file=first.token_file)
        st = app.extensions["robot_dashboard"]
        st.robots.start()
        assert wait_for(lambda: {link.name for link in st.robots.links if link.online} == {ALPHA, BETA}, 20)
        for link in st.robots.links:
            link.subscribe("camera/front")
        assert wait_for(lambda: all(link.age("camera/front") is not None for link in st.robots.links), 20)
        learner = users.create_external_user(st.db, "lti-learner", "operator")  # operators may drive
        users.set_robot_scope(st.db, "lti-learner", [ALPHA])
        olga = users.create_user(st.db, "olga", PASSWORD, "operator")
        app.tokens = {"learner": tokens.create(st.db, learner["id"], "operator")[0],
                      "olga": tokens.create(st.db, olga["id"], "operator")[0]}
        app.first_agent = first
        yield app
        st.robots.stop()
    finally:
        first.stop()
        second.stop()


def _get(app, who: str, path: str):
    return app.test_client().get(path, headers={"Authorization": f"Bearer {app.tokens[who]}"})


def _sio(app, who: str, namespace: str):
    client = app.extensions["robot_dashboard"].socketio.test_client(app, namespace=namespace,
                                                                    auth={"token": app.tokens[who]})
    assert client.is_connected(namespace)
    return client


def test_the_robot_outside_the_scope_is_not_found_on_rest_routes(two_robots):
    app = two_robots
    assert [r["name"] for r in _get(app, "learner", "/api/robots").json] == [ALPHA]
    assert sorted(r["name"] for r in _get(app, "olga", "/api/robots").json) == [ALPHA, BETA]
    assert _get(app, "learner", f"/api/teleop/{ALPHA}/state").status_code == 200
    assert _get(app, "learner", f"/api/teleop/{BETA}/state").status_code == 404
    assert _get(app, "olga", f"/api/teleop/{BETA}/state").status_code == 200
    assert _get(app, "learner", f"/api/camera/{ALPHA}/front/snapshot").data[:2] == b"\xff\xd8"
    assert _get(app, "learner", f"/api/camera/{BETA}/front/snapshot").status_code == 404
    assert _get(app, "olga", f"/api/camera/{BETA}/front/snapshot").data[:2] == b"\xff\xd8"
    assert _get(app, "learner", f"/api/camera/{BETA}/front/mjpeg").status_code == 404
    assert _get(app, "learner", f"/api/teleop/{BETA}/recordings").status_code == 404
    listed = {c["robot"] for c in _get(app, "learner", "/api/camera/cameras").json}
    assert listed == {ALPHA}
    # the Drive page of the learner: only its robot to choose, even when it asks for the other
    page = _get(app, "learner", f"/teleop/drive?robot={BETA}").get_data(as_text=True)
    assert f"/api/teleop/{ALPHA}/state" in page and BETA not in page


def test_the_fleet_snapshot_shows_a_scoped_principal_only_its_robots(two_robots):
    app = two_robots

    def names(who: str):
        reply = _get(app, who, "/api/fleet/robots")
        return sorted(r["name"] for r in reply.json["robots"]) if reply.status_code == 200 else None

    assert wait_for(lambda: names("olga") == [ALPHA, BETA], 20), names("olga")
    assert names("learner") == [ALPHA]  # the same shared snapshot, cut to the learner's scope
    olga_tag = _get(app, "olga", "/api/fleet/robots").headers["ETag"]
    assert _get(app, "learner", "/api/fleet/robots").headers["ETag"] != olga_tag  # no 304 across scopes


def test_the_robot_outside_the_scope_is_not_found_on_socketio(two_robots):
    app = two_robots
    teleop, camera = _sio(app, "learner", "/teleop"), _sio(app, "learner", "/camera")
    for event in ("join", "acquire"):
        refused = teleop.emit(event, {"robot": BETA}, namespace="/teleop", callback=True)
        assert refused["error"]["code"] == "not_found", (event, refused)
    drive = teleop.emit("drive", {"robot": BETA, "v": 0.2, "omega": 0, "seq": 1}, namespace="/teleop", callback=True)
    assert drive["error"]["code"] == "not_found"
    assert camera.emit("watch", {"camera": f"{BETA}/front"}, namespace="/camera", callback=True)["error"]["code"] \
        == "not_found"
    # its own robot: joined, driven
    assert teleop.emit("join", {"robot": ALPHA}, namespace="/teleop", callback=True)["ok"]
    assert teleop.emit("acquire", {"robot": ALPHA}, namespace="/teleop", callback=True)["ok"]
    assert teleop.emit("drive", {"robot": ALPHA, "v": 0.2, "omega": 0, "seq": 2}, namespace="/teleop",
                       callback=True)["ok"]
    assert camera.emit("watch", {"camera": f"{ALPHA}/front"}, namespace="/camera", callback=True)["ok"]
    # an unscoped operator reaches the other robot the same way
    olga = _sio(app, "olga", "/teleop")
    assert olga.emit("join", {"robot": BETA}, namespace="/teleop", callback=True)["ok"]
    teleop.disconnect(namespace="/teleop")
    camera.disconnect(namespace="/camera")
    olga.disconnect(namespace="/teleop")


def test_the_status_bar_names_only_the_robots_of_the_scope(two_robots):
    app = two_robots
    page = _get(app, "learner", "/").get_data(as_text=True)
    assert f'data-robot="{ALPHA}"' in page and f'data-robot="{BETA}"' not in page
    page = _get(app, "olga", "/").get_data(as_text=True)
    assert f'data-robot="{ALPHA}"' in page and f'data-robot="{BETA}"' in page


def test_a_robot_attached_while_running_is_pushed_only_to_those_who_may_see_it(two_robots, tmp_path):
    from dashboard.api import attach_robot, detach_robot

    app = two_robots
    learner, olga = _sio(app, "learner", "/"), _sio(app, "olga", "/")
    learner.get_received("/"), olga.get_received("/")
    third = AgentProcess(tmp_path / "c", "--token-file", str(app.first_agent.token_file), robot=GAMMA)
    try:
        with app.app_context():
            link = attach_robot(third.address, app.first_agent.token)
        assert wait_for(lambda: link.online, 20)

        def pushed(client) -> list[list[str]]:
            return [[r["name"] for r in m["args"][0]] for m in client.get_received("/") if m["name"] == "robots"]

        assert wait_for(lambda: GAMMA in [r["name"] for r in _get(app, "olga", "/api/robots").json], 10)
        seen_by_olga = pushed(olga)
        assert any(GAMMA in names for names in seen_by_olga), seen_by_olga
        seen_by_learner = pushed(learner)
        assert seen_by_learner and all(names == [ALPHA] for names in seen_by_learner), seen_by_learner
        assert GAMMA not in [r["name"] for r in _get(app, "learner", "/api/robots").json]
        # the Autolab's lab is the configured robots: a package's own agent is not its to run experiments on
        lab = _get(app, "olga", "/api/autolab/lab")
        assert lab.status_code == 200 and sorted(r["name"] for r in lab.json["robots"]) == [ALPHA, BETA], lab.json
        # once the scope names it, the learner reaches it (a scope is names, not a list frozen at login)
        st = app.extensions["robot_dashboard"]
        users.set_robot_scope(st.db, "lti-learner", [ALPHA, GAMMA])
        assert _get(app, "learner", f"/api/teleop/{GAMMA}/state").status_code == 200
        with app.app_context():
            assert detach_robot(link) is True and detach_robot(link) is False
        assert GAMMA not in [r["name"] for r in _get(app, "olga", "/api/robots").json]
        assert _get(app, "olga", f"/api/teleop/{GAMMA}/state").status_code == 404
    finally:
        third.stop()
        learner.disconnect(namespace="/")
        olga.disconnect(namespace="/")


def test_attach_robot_refuses_bad_input(two_robots):
    from dashboard.api import Invalid, attach_robot

    app = two_robots
    with app.app_context():
        for address, token in (("ftp:somewhere", "t" * 32), (app.first_agent.address, "t" * 32),
                               ("unix:/nonexistent/x.sock", "short")):
            with pytest.raises(Invalid):
                attach_robot(address, token)


def test_a_scope_changed_or_a_token_revoked_while_connected_holds_at_the_next_push(two_robots, tmp_path):
    """The status bar's pushes follow the principal as it is now, not as it was at connection:
    a learner whose scope changed gets the new scope's robots only; a revoked token gets none."""
    from dashboard.api import attach_robot, detach_robot

    app = two_robots
    st = app.extensions["robot_dashboard"]
    learner, olga = _sio(app, "learner", "/"), _sio(app, "olga", "/")
    learner.get_received("/"), olga.get_received("/")
    users.set_robot_scope(st.db, "lti-learner", [BETA])  # while connected
    tokens.revoke(st.db, tokens.resolve(st.db, app.tokens["olga"])["id"])

    def pushed(client) -> list[list[str]]:
        return [[r["name"] for r in m["args"][0]] for m in client.get_received("/") if m["name"] == "robots"]

    third = AgentProcess(tmp_path / "c", "--token-file", str(app.first_agent.token_file), robot=GAMMA)
    try:
        with app.app_context():
            link = attach_robot(third.address, app.first_agent.token)  # pushes: attached, then online
        assert wait_for(lambda: link.online, 20)
        seen_by_learner: list = []
        assert wait_for(lambda: seen_by_learner.extend(pushed(learner)) or len(seen_by_learner) >= 2, 10)
        assert all(names == [BETA] for names in seen_by_learner), seen_by_learner
        assert pushed(olga) == []
        with app.app_context():
            detach_robot(link)
    finally:
        third.stop()
        learner.disconnect(namespace="/")
        olga.disconnect(namespace="/")
