"""Robot scopes (issue 19): an account limited to some robots, kept in the core database (schema
version 3), carried by every principal of the account (its sessions and tokens), and applied by
one view of the robots (``Robots.for_principal``); robots attached while running."""

from __future__ import annotations

import threading

import pytest
from sqlalchemy import text

from dashboard.auth import roles, tokens, users
from dashboard.auth.identity import principal_for_credential
from dashboard.auth.principal import Anonymous, Principal
from dashboard.robots.link import RobotLink
from dashboard.robots.registry import Robots, ScopedRobots
from dashboard.storage import Database, migrate
from dashboard.storage.migrations import current_version
from dashboard.storage.schema import CORE_MIGRATIONS

TOKEN = "t" * 32


def _db(tmp_path) -> Database:
    db = Database(f"sqlite:///{tmp_path / 'd.db'}")
    migrate(db, "core", CORE_MIGRATIONS)
    roles.ensure_builtin_roles(db)
    return db


def _named(name: str, address: str) -> RobotLink:
    """A link that is not started, as if its agent had described itself as ``name``."""
    link = RobotLink(address, TOKEN)
    link.description = {"name": name}
    return link


def test_a_database_of_version_2_gets_the_robot_scopes_table_and_keeps_its_accounts(tmp_path):
    db = Database(f"sqlite:///{tmp_path / 'd.db'}")
    assert migrate(db, "core", CORE_MIGRATIONS[:2]) == 2
    roles.ensure_builtin_roles(db)
    users.create_user(db, "ada", "correct horse battery staple", "operator")
    assert migrate(db, "core", CORE_MIGRATIONS) == 3 == current_version(db, "core")
    assert users.robot_scope(db, "ada") is None  # made before: every robot, as before
    with db.read() as conn:
        assert conn.execute(text("SELECT count(*) FROM robot_scopes")).scalar() == 0


def test_a_scope_is_stored_read_lifted_and_goes_with_its_account(tmp_path):
    db = _db(tmp_path)
    users.create_external_user(db, "lti-learner", "viewer")
    assert users.robot_scope(db, "lti-learner") is None
    assert users.set_robot_scope(db, "lti-learner", ["beta", "alpha", "alpha"]) == {"alpha", "beta"}
    assert users.robot_scope(db, "lti-learner") == {"alpha", "beta"}
    assert users.set_robot_scope(db, "lti-learner", []) == frozenset()
    assert users.robot_scope(db, "lti-learner") == frozenset()  # none: not every robot
    assert users.set_robot_scope(db, "lti-learner", None) is None
    assert users.robot_scope(db, "lti-learner") is None
    users.set_robot_scope(db, "lti-learner", ["alpha"])
    users.remove_user(db, "lti-learner")
    with db.read() as conn:
        assert conn.execute(text("SELECT count(*) FROM robot_scopes")).scalar() == 0
    users.create_external_user(db, "lti-learner", "viewer")  # the name again: a new account, every robot
    assert users.robot_scope(db, "lti-learner") is None


@pytest.mark.parametrize("bad", [["bad name"], ["x" * 200], [""], [f"r{i}" for i in range(65)], [3]])
def test_a_malformed_scope_is_refused(tmp_path, bad):
    db = _db(tmp_path)
    users.create_external_user(db, "lti-learner", "viewer")
    with pytest.raises(users.UserError):
        users.set_robot_scope(db, "lti-learner", bad)
    assert users.robot_scope(db, "lti-learner") is None


def test_an_unreadable_stored_scope_means_no_robot():
    assert users.parse_scope(None) is None
    assert users.parse_scope("not json") == frozenset()
    assert users.parse_scope('{"a": 1}') == frozenset()
    assert users.parse_scope('["a", 2]') == {"a"}


def test_every_token_of_a_scoped_account_carries_the_scope(make_app):
    app = make_app()
    st = app.extensions["robot_dashboard"]
    scoped = users.create_external_user(st.db, "lti-learner", "operator")
    free = users.create_user(st.db, "olga", "correct horse battery staple", "operator")
    users.set_robot_scope(st.db, "lti-learner", ["alpha"])
    scoped_token, _ = tokens.create(st.db, scoped["id"], "operator")
    free_token, _ = tokens.create(st.db, free["id"], "operator")
    with app.test_request_context():
        assert principal_for_credential(scoped_token).robots == {"alpha"}
        assert principal_for_credential(free_token).robots is None
        users.set_robot_scope(st.db, "lti-learner", ["alpha", "beta"])  # a token made before follows
        assert principal_for_credential(scoped_token).robots == {"alpha", "beta"}


def test_a_scoped_view_lists_gets_and_reports_only_its_robots():
    alpha, beta = _named("alpha", "unix:/nonexistent/a.sock"), _named("beta", "unix:/nonexistent/b.sock")
    robots = Robots([alpha, beta])
    everyone = Principal(kind="token", name="olga", role="operator")
    learner = Principal(kind="token", name="lti-x", role="operator", robots=frozenset({"alpha"}))
    nobody = Principal(kind="token", name="lti-y", role="operator", robots=frozenset())
    assert robots.for_principal(everyone) is robots and robots.for_principal(Anonymous()) is robots
    view = robots.for_principal(learner)
    assert isinstance(view, ScopedRobots)
    assert view.links == [alpha] and view.get("alpha") is alpha and view.get("beta") is None
    assert [s["name"] for s in view.statuses(with_pose=False)] == ["alpha"]
    assert robots.for_principal(nobody).links == [] and robots.for_principal(nobody).get("alpha") is None


def test_robots_attached_while_running_are_listed_and_removed_once():
    changes = []
    robots = Robots([], on_change=changes.append)
    first = _named("alpha", "unix:/nonexistent/a.sock")
    robots.add(first)
    with pytest.raises(ValueError, match="linked already"):
        robots.add(_named("again", "unix:/nonexistent/a.sock"))
    assert robots.get("alpha") is first and changes == [first]
    assert robots.remove(first) is True and robots.remove(first) is False
    assert robots.links == [] and changes == [first, first]
    robots.stop()
    with pytest.raises(RuntimeError, match="stopping"):
        robots.add(_named("late", "unix:/nonexistent/late.sock"))


def test_links_added_and_removed_from_many_threads_leave_a_consistent_list():
    robots = Robots([])
    links = [_named(f"r{i}", f"unix:/nonexistent/{i}.sock") for i in range(80)]
    seen_sizes = []

    def churn(part):
        for link in part:
            robots.add(link)
            seen_sizes.append(len(robots.links))
        for link in part[::2]:
            assert robots.remove(link)

    threads = [threading.Thread(target=churn, args=(links[i::4],)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(link.name for link in robots.links) == sorted(link.name for i, link in enumerate(links)
                                                                if (i // 4) % 2 == 1)
    assert all(0 < n <= 80 for n in seen_sizes)


def test_the_course_doc_lists_every_setting_of_the_lti_package():
    from helpers import ROOT

    from packages.lti.settings import Settings

    doc = (ROOT / "docs" / "courses.md").read_text()
    assert [f for f in Settings.model_fields if f"`{f}`" not in doc] == []
