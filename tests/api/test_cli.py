"""The real ``dashboard`` console script."""

import requests
from helpers import BROKEN, HELLO, PASSWORD, cli


def test_users_commands(tmp_path):
    d = tmp_path / "data"
    add = cli("users", "add", "ada", "--role", "operator", "--display-name", "Ada L.", data_dir=d, input=PASSWORD + "\n")
    assert add.returncode == 0, add.stderr
    assert "ada" in cli("users", "list", data_dir=d).stdout
    assert cli("users", "set-role", "ada", "developer", data_dir=d).returncode == 0
    listed = cli("users", "list", "--json", data_dir=d).stdout
    assert '"role": "developer"' in listed
    dup = cli("users", "add", "ada", "--role", "viewer", data_dir=d, input=PASSWORD + "\n")
    assert dup.returncode != 0 and "already exists" in dup.stderr
    short = cli("users", "add", "bob", "--role", "viewer", data_dir=d, input="short\n")
    assert short.returncode != 0 and "at least 8" in short.stderr
    badrole = cli("users", "add", "bob", "--role", "emperor", data_dir=d, input=PASSWORD + "\n")
    assert badrole.returncode != 0 and "no role" in badrole.stderr
    assert cli("users", "remove", "ada", data_dir=d).returncode == 0
    assert "ada" not in cli("users", "list", data_dir=d).stdout


def test_tokens_commands_and_token_works_against_server(tmp_path, live_server):
    server = live_server()
    d = server.data_dir
    assert cli("users", "add", "bot", "--role", "operator", data_dir=d, input=PASSWORD + "\n").returncode == 0
    created = cli("tokens", "create", "--user", "bot", "--role", "viewer", "--name", "ci", data_dir=d)
    assert created.returncode == 0, created.stderr
    token = created.stdout.strip().splitlines()[-1]
    assert token.startswith("rdt_")
    me = requests.get(server.url + "/api/core/me", headers={"Authorization": f"Bearer {token}"}, timeout=5)
    assert me.status_code == 200 and me.json()["role"] == "viewer"
    token_id = token.split("_")[1]
    assert token_id in cli("tokens", "list", data_dir=d).stdout
    assert cli("tokens", "revoke", token_id, data_dir=d).returncode == 0
    again = requests.get(server.url + "/api/core/me", headers={"Authorization": f"Bearer {token}"}, timeout=5)
    assert again.status_code == 401


def test_packages_list_and_check(tmp_path):
    d = tmp_path / "data"
    listed = cli("packages", "list", data_dir=d)
    assert listed.returncode == 0 and "core" in listed.stdout
    good = cli("packages", "check", str(HELLO), data_dir=d)
    assert good.returncode == 0 and "hello" in good.stdout and "active" in good.stdout
    bad = cli("packages", "check", str(BROKEN / "crashing_setup"), data_dir=d)
    assert bad.returncode == 1 and "setup exploded on purpose" in bad.stdout


def test_serve_prints_setup_url_and_defaults_to_loopback(live_server):
    server = live_server()
    assert server.setup_url and server.setup_url.startswith(server.url + "/setup?token=")
    assert requests.get(server.setup_url, timeout=5).status_code == 200
    assert requests.get(server.url + "/setup?token=guess", timeout=5).status_code == 403


def test_bad_config_is_a_clear_error(tmp_path):
    d = tmp_path / "data"
    d.mkdir()
    (d / "settings.toml").write_text("port = 'x'\n")
    result = cli("users", "list", data_dir=d)
    assert result.returncode != 0 and "port" in result.stderr and "Traceback" not in result.stderr
