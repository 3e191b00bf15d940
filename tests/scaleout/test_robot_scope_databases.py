"""Robot scopes (core schema version 3) on PostgreSQL as on SQLite: stored, read with every
session and token of the account, and gone with the account."""

from __future__ import annotations

import pytest
from helpers import PASSWORD
from sqlalchemy import text

from dashboard.auth import roles, sessions, tokens, users
from dashboard.storage import Database, migrate
from dashboard.storage.schema import CORE_MIGRATIONS

from services import Postgres, missing_binaries

pytestmark = pytest.mark.timeout(300)


@pytest.fixture(scope="module")
def postgres():
    missing = missing_binaries()
    if missing:
        pytest.fail(f"missing {', '.join(missing)}: run `make test` (it installs Debian's postgresql as root)")
    server = Postgres()
    yield server
    server.stop()


_names = iter(range(10_000))


@pytest.fixture(params=["sqlite", "postgresql"])
def db(request, tmp_path):
    if request.param == "sqlite":
        url = f"sqlite:///{tmp_path / 'd.db'}"
    else:
        url = request.getfixturevalue("postgres").create_database(f"scope{next(_names)}")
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
