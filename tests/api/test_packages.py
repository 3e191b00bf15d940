"""Package loading: good, invalid, crashing, incompatible, condition false, folder, safe mode."""

import pytest
from helpers import BROKEN, HELLO, cli

from dashboard.api import PackageError
from dashboard.state import EXTENSION
from dashboard.storage.package_settings import PackageSettings


def states(app):
    return {p["id"]: p for p in app.extensions[EXTENSION].registry.all_described()}


def test_folder_package_contributes_page_api_static_settings(app, logged_in):
    client, csrf = logged_in("viewer")
    page = client.get("/hello/greeting")
    assert page.status_code == 200
    assert "Hello from a package" in page.get_data(as_text=True)
    resp = client.post("/api/hello/greeting", json={"name": "Ada"}, headers={"X-CSRFToken": csrf})
    assert resp.status_code == 200 and resp.json == {"text": "Hello, Ada."}
    js = client.get("/static/pkg/hello/hello.js")
    assert js.status_code == 200 and b"dashboard.api" in js.data
    assert states(app)["hello"]["source"] == "folder"


def test_package_settings_change_applies_at_once_and_persists(app, accounts):
    client = app.test_client()
    admin = {"Authorization": f"Bearer {accounts['admin']}"}
    resp = client.put("/api/core/settings/hello", json={"greeting": "Moin", "excited": True}, headers=admin)
    assert resp.status_code == 200, resp.json
    greet = client.post("/api/hello/greeting", json={"name": "Ada"}, headers=admin)
    assert greet.json == {"text": "Moin, Ada!"}
    saved = PackageSettings(app.extensions[EXTENSION].db)  # kept in the database
    assert saved.choices()[1]["hello"].settings["greeting"] == "Moin"
    bad = client.put("/api/core/settings/hello", json={"greeting": "x" * 41}, headers=admin)
    assert bad.status_code == 422 and bad.json["error"]["code"] == "invalid_settings"
    assert saved.choices()[1]["hello"].settings["greeting"] == "Moin"  # nothing lost


def test_broken_packages_are_disabled_and_reported_app_still_starts(make_app, accounts_for):
    app = make_app(packages=[HELLO, *sorted(BROKEN.iterdir())])
    found = states(app)
    assert found["hello"]["state"] == "active"
    assert found["bad_manifest"]["state"] == "error" and "invalid manifest" in found["bad_manifest"]["error"]
    assert found["crashing"]["state"] == "error" and "setup exploded on purpose" in found["crashing"]["error"]
    assert found["importerror"]["state"] == "error" and "module_that_does_not_exist" in found["importerror"]["error"]
    assert found["future"]["state"] == "error" and "incompatible" in found["future"]["error"]
    assert found["hidden"]["state"] == "active"
    # the crashing package's blueprint was not mounted; its page is not served
    tokens = accounts_for(app)
    client = app.test_client()
    headers = {"Authorization": f"Bearer {tokens['admin']}"}
    assert client.get("/crashing/main", headers=headers).status_code == 404
    # the admin Packages page shows the errors
    page = client.get("/core/packages", headers=headers).get_data(as_text=True)
    assert "setup exploded on purpose" in page and "invalid manifest" in page


def test_condition_false_hides_page_and_menu(make_app, accounts_for):
    app = make_app(packages=[BROKEN / "hidden"])
    tokens = accounts_for(app)
    client = app.test_client()
    headers = {"Authorization": f"Bearer {tokens['viewer']}"}
    home = client.get("/", headers=headers).get_data(as_text=True)
    assert "Hidden page" not in home
    resp = client.get("/hidden/main", headers=headers)
    assert resp.status_code == 404 and "hidden.never" in resp.json["error"]["message"]


def test_safe_mode_loads_bundled_packages_only(make_app):
    app = make_app(packages=[HELLO], safe_mode=True)
    found = states(app)
    assert "hello" not in found and {"core", "camera", "teleop"} <= set(found)
    assert {p["source"] for p in found.values()} == {"bundled"}


def test_disable_and_enable_package_at_runtime(app, accounts):
    client = app.test_client()
    admin = {"Authorization": f"Bearer {accounts['admin']}"}
    viewer = {"Authorization": f"Bearer {accounts['viewer']}"}
    assert client.post("/api/core/packages/hello/disable", headers=admin).json["state"] == "disabled"
    assert client.get("/hello/greeting", headers=viewer).status_code == 404
    assert client.post("/api/hello/greeting", json={"name": "A"}, headers=viewer).status_code == 404
    resp = client.post("/api/core/packages/hello/enable", headers=admin)
    assert resp.json == {"id": "hello", "state": "active", "restart_required": False}
    assert client.get("/hello/greeting", headers=viewer).status_code == 200
    assert client.post("/api/core/packages/core/disable", headers=admin).status_code == 409


def test_disabled_in_settings_is_not_loaded(make_app):
    app = make_app(packages=[HELLO], disabled_packages=["hello"])
    assert states(app)["hello"]["state"] == "disabled"


def test_installed_distribution_package_via_entry_point(make_app, tmp_path, monkeypatch, accounts_for):
    """A package shipped in an installed distribution, found through the entry point group."""
    import shutil
    import sys

    site = tmp_path / "site"
    module_dir = site / "hello_dist"
    shutil.copytree(HELLO, module_dir)
    (module_dir / "__init__.py").write_text("")
    dist = site / "hello_dist-1.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: hello-dist\nVersion: 1.0\n")
    (dist / "entry_points.txt").write_text("[robot_dashboard.packages]\nhello = hello_dist.hooks\n")
    monkeypatch.syspath_prepend(str(site))
    app = make_app()
    found = states(app)
    assert found["hello"]["source"] == "installed" and found["hello"]["state"] == "active"
    tokens = accounts_for(app)
    resp = app.test_client().post("/api/hello/greeting", json={"name": "Ada"},
                                  headers={"Authorization": f"Bearer {tokens['viewer']}"})
    assert resp.json == {"text": "Hello, Ada."}
    for name in [m for m in sys.modules if m.startswith("hello_dist")]:
        del sys.modules[name]


# -- what the loader refuses, each with a message naming the file ------------------------------

PEERS = BROKEN.parent / "peers"
REFUSED = {
    "misspelled_hook": "hooks.py: unknown hook 'dashboard_setpu' (did you mean 'dashboard_setup'?)",
    "missing_template": "package.toml: page 'main': its template templates/main.html does not exist",
    "unknown_permission": "package.toml: page 'main': permission 'camera.veiw' is not declared by any active package",
    "unknown_role": "package.toml: permission 'use': unknown role 'operater'",
    "unmet_requires": "package.toml: requires package 'no_such_package', which is not installed",
    "leaky_import": "hooks.py:2: imports dashboard.state: packages import only dashboard.api of the dashboard",
}


@pytest.mark.parametrize("folder", sorted(REFUSED))
def test_packages_check_rejects_a_broken_package_naming_the_file(tmp_path, folder):
    result = cli("packages", "check", str(BROKEN / folder), data_dir=tmp_path / "data")
    assert result.returncode == 1, result.stdout + result.stderr
    assert folder in result.stdout and "error" in result.stdout
    assert REFUSED[folder] in result.stdout


def test_the_loader_disables_them_and_keeps_the_rest(make_app):
    app = make_app(packages=[HELLO, *(BROKEN / f for f in REFUSED)])
    found = states(app)
    assert found["hello"]["state"] == "active"
    for folder, message in REFUSED.items():
        assert found[folder]["state"] == "error" and message in found[folder]["error"], found[folder]


def test_a_misspelled_hook_is_not_left_registered(make_app):
    app = make_app(packages=[BROKEN / "misspelled_hook", HELLO])
    registry = app.extensions[EXTENSION].registry
    registry.pm.check_pending()  # nothing pending: the broken module was unregistered


def test_a_package_disabled_for_its_requires_takes_its_dependents_along(make_app):
    app = make_app(packages=[HELLO, PEERS / "uses_hello"], disabled_packages=["hello"])
    found = states(app)
    assert found["hello"]["state"] == "disabled"
    assert found["uses_hello"]["state"] == "error"
    assert "requires package 'hello', which is disabled" in found["uses_hello"]["error"]


def test_peer_static_url_for_a_required_package_only(make_app, accounts_for):
    app = make_app(packages=[HELLO, PEERS / "uses_hello"])
    assert states(app)["uses_hello"]["state"] == "active"
    client = app.test_client()
    headers = {"Authorization": f"Bearer {accounts_for(app)['viewer']}"}
    page = client.get("/uses_hello/main", headers=headers)
    assert page.status_code == 200 and 'src="/static/pkg/hello/hello.js"' in page.get_data(as_text=True)
    assert client.get("/static/pkg/hello/hello.js").status_code == 200
    package = app.extensions[EXTENSION].registry.packages["uses_hello"]
    with app.test_request_context():
        with pytest.raises(PackageError, match="without listing it in requires"):
            package.peer_static_url("camera", "camera.css")


def settings_file(tmp_path, text: str):
    from dashboard.config import SETTINGS_FILE

    (tmp_path / "data").mkdir(exist_ok=True)
    (tmp_path / "data" / SETTINGS_FILE).write_text(text)


def test_settings_written_at_an_older_version_are_migrated(make_app, tmp_path):
    settings_file(tmp_path, '[packages.settings_v2]\nword = "Moin"\n')  # written before versions
    app = make_app(packages=[PEERS / "settings_v2"])
    registry = app.extensions[EXTENSION].registry
    assert states(app)["settings_v2"]["state"] == "active"
    assert registry.settings("settings_v2").greeting == "Moin"


def test_settings_from_a_newer_version_disable_the_package(make_app, tmp_path):
    settings_file(tmp_path, '[packages.settings_v2]\ngreeting = "Moin"\nsettings_version = 3\n')
    app = make_app(packages=[PEERS / "settings_v2"])
    found = states(app)["settings_v2"]
    assert found["state"] == "error" and "version 3; this package knows up to 2" in found["error"]


def test_saved_settings_carry_their_version(make_app, accounts_for):
    app = make_app(packages=[PEERS / "settings_v2"])
    client = app.test_client()
    headers = {"Authorization": f"Bearer {accounts_for(app)['admin']}"}
    resp = client.put("/api/core/settings/settings_v2", json={"greeting": "Hej"}, headers=headers)
    assert resp.status_code == 200, resp.json
    assert resp.json["values"] == {"greeting": "Hej"}
    stored = PackageSettings(app.extensions[EXTENSION].db).choices()[1]["settings_v2"].settings
    assert stored == {"greeting": "Hej", "settings_version": 2}
