"""Robot scopes (core schema version 3) on PostgreSQL as on SQLite: stored, read with every
session and token of the account, and gone with the account."""

from __future__ import annotations

import pytest
from helpers import PASSWORD
from sqlalchemy import text

from dashboard.auth import roles, sessions, tokens, users
from dashboard.storage import Database, migrate
from dashboard.storage.schema import CORE_MIGRATIONS


pytestmark = pytest.mark.timeout(300)


@pytest.fixture
def db(url):
    database = Database(url)
    migrate(database, "core", CORE_MIGRATIONS)
    roles.ensure_builtin_roles(database)
    yield database
    database.dispose()


def test_a_scope_travels_with_the_accounts_sessions_and_tokens_and_goes_with_it(db):
    learner = users.create_external_user(db, "lti-ada", "operator")
    olga = users.create_user(db, "olga", PASSWORD, "operator")
    secret, _ = tokens.create(db, learner["id"], "operator")
    sid = sessions.create(db, learner["id"], 3600)
    assert tokens.resolve(db, secret)["user_robots"] is None and sessions.load(db, sid)["user_robots"] is None
    users.set_robot_scope(db, "lti-ada", ["learner-1", "lab"])
    assert users.parse_scope(tokens.resolve(db, secret)["user_robots"]) == {"learner-1", "lab"}
    assert users.parse_scope(sessions.load(db, sid)["user_robots"]) == {"learner-1", "lab"}
    assert users.robot_scope(db, "olga") is None
    olga_token, _ = tokens.create(db, olga["id"], "operator")
    assert tokens.resolve(db, olga_token)["user_robots"] is None
    users.remove_user(db, "lti-ada")
    with db.read() as conn:
        assert conn.execute(text("SELECT count(*) FROM robot_scopes")).scalar() == 0
