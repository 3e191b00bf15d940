"""An admin's package settings and switches live in the database: two dashboards on one database
(here two apps on one SQLite file; tests/scaleout does it with two processes on PostgreSQL)
serve what was saved through either, a restart keeps it, and the settings file stays the
default under it."""

import logging

from helpers import HELLO, wait_for

from dashboard.cms.registry import SETTINGS_POLL_S
from dashboard.state import EXTENSION
from dashboard.storage.package_settings import PackageSettings

SEEN_WITHIN_S = 10 * SETTINGS_POLL_S + 5  # generous on a loaded machine; the design says one poll


def greeting(app, token):
    resp = app.test_client().post("/api/hello/greeting", json={"name": "Ada"},
                                  headers={"Authorization": f"Bearer {token}"})
    return resp.json["text"] if resp.status_code == 200 else resp.status_code


def test_settings_saved_through_one_dashboard_are_served_by_the_other_and_kept(make_app, accounts_for):
    a = make_app(packages=[HELLO])
    b = make_app(packages=[HELLO])
    tokens = accounts_for(a)
    assert greeting(b, tokens["viewer"]) == "Hello, Ada."
    resp = a.test_client().put("/api/core/settings/hello", json={"greeting": "Moin", "excited": True},
                               headers={"Authorization": f"Bearer {tokens['admin']}"})
    assert resp.status_code == 200, resp.json
    assert greeting(a, tokens["viewer"]) == "Moin, Ada!"  # at once where it was saved
    assert wait_for(lambda: greeting(b, tokens["viewer"]) == "Moin, Ada!", SEEN_WITHIN_S), \
        greeting(b, tokens["viewer"])
    seen_by_b = b.test_client().get("/api/core/settings/hello", headers={"Authorization": f"Bearer {tokens['admin']}"})
    assert seen_by_b.json["values"] == {"greeting": "Moin", "excited": True}
    restarted = make_app(packages=[HELLO])  # a new process on the same database
    assert greeting(restarted, tokens["viewer"]) == "Moin, Ada!"


def test_the_settings_file_is_the_default_until_an_admin_saves(make_app, accounts_for, tmp_path):
    from dashboard.config import SETTINGS_FILE

    data = tmp_path / "data"
    data.mkdir()
    (data / SETTINGS_FILE).write_text('[packages.hello]\ngreeting = "Servus"\n')
    a = make_app(packages=[HELLO])
    tokens = accounts_for(a)
    assert greeting(a, tokens["viewer"]) == "Servus, Ada."
    client = a.test_client()
    assert client.put("/api/core/settings/hello", json={"greeting": "Moin"},
                      headers={"Authorization": f"Bearer {tokens['admin']}"}).status_code == 200
    assert 'greeting = "Servus"' in (data / SETTINGS_FILE).read_text()  # the file is not written
    assert greeting(make_app(packages=[HELLO]), tokens["viewer"]) == "Moin, Ada."  # the admin's wins


def test_a_package_disabled_through_one_dashboard_is_disabled_in_the_other(make_app, accounts_for):
    a = make_app(packages=[HELLO])
    b = make_app(packages=[HELLO])
    tokens = accounts_for(a)
    admin = {"Authorization": f"Bearer {tokens['admin']}"}
    viewer = {"Authorization": f"Bearer {tokens['viewer']}"}
    assert a.test_client().post("/api/core/packages/hello/disable", headers=admin).json["state"] == "disabled"
    assert wait_for(lambda: b.test_client().get("/hello/greeting", headers=viewer).status_code == 404, SEEN_WITHIN_S)
    assert greeting(b, tokens["viewer"]) == 404
    assert make_app(packages=[HELLO]).extensions[EXTENSION].registry.packages["hello"].state == "disabled"
    assert a.test_client().post("/api/core/packages/hello/enable", headers=admin).json == {
        "id": "hello", "state": "active", "restart_required": False}
    assert wait_for(lambda: greeting(b, tokens["viewer"]) == "Hello, Ada.", SEEN_WITHIN_S)


def test_a_process_s_own_disabled_list_is_kept(make_app, accounts_for):
    """A package disabled in one process's settings file (e.g. one that runs in the primary
    only) is not started there when an admin enables it through another process."""
    a = make_app(packages=[HELLO])
    b = make_app(packages=[HELLO], disabled_packages=["hello"])
    tokens = accounts_for(a)
    admin = {"Authorization": f"Bearer {tokens['admin']}"}
    assert a.test_client().post("/api/core/packages/hello/disable", headers=admin).status_code == 200
    assert a.test_client().post("/api/core/packages/hello/enable", headers=admin).status_code == 200
    b.extensions[EXTENSION].registry.follow_shared_choices(force=True)
    assert b.extensions[EXTENSION].registry.packages["hello"].state == "disabled"
    assert greeting(a, tokens["viewer"]) == "Hello, Ada."


def test_shared_settings_this_process_cannot_use_or_read_leave_its_own_in_use(make_app, accounts_for, caplog,
                                                                            monkeypatch):
    a = make_app(packages=[HELLO])
    tokens = accounts_for(a)
    registry = a.extensions[EXTENSION].registry
    shared = PackageSettings(a.extensions[EXTENSION].db)
    shared.save_settings("hello", {"greeting": "Hi", "settings_version": 9}, "newer-version")  # a newer release's
    with caplog.at_level(logging.WARNING, logger="dashboard.cms"):
        registry.follow_shared_choices(force=True)
    assert greeting(a, tokens["viewer"]) == "Hello, Ada."
    assert "the shared settings are not used here" in caplog.text and "version 9" in caplog.text
    shared.save_settings("hello", {"greeting": "Hi"}, "admin")

    def broken(self):
        raise OSError("database gone")

    with monkeypatch.context() as patched:
        patched.setattr(PackageSettings, "revision", broken)
        caplog.clear()
        with caplog.at_level(logging.WARNING, logger="dashboard.cms"):
            registry.follow_shared_choices(force=True)
        assert greeting(a, tokens["viewer"]) == "Hello, Ada." and "keeping those in use" in caplog.text
    registry.follow_shared_choices(force=True)
    assert greeting(a, tokens["viewer"]) == "Hi, Ada."
