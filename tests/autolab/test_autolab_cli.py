"""`dashboard autolab agents ...`: agents are declared by an admin on the machine, never over HTTP."""

from __future__ import annotations

import json
import subprocess

from servers import BIN


def dashboard(*args, data_dir):
    return subprocess.run([str(BIN / "dashboard"), "autolab", *args[:2], "--data-dir", str(data_dir), *args[2:]],
                          capture_output=True, text=True, timeout=60)


def test_agents_are_added_and_listed(tmp_path):
    added = dashboard("agents", "add", "baseline", "--env", "LOG=debug", "--env", "X=1", "--", "python3", "agent.py",
                      "--data-dir", "kept", data_dir=tmp_path)
    assert added.returncode == 0, added.stderr
    assert "added agent baseline (command: python3 agent.py --data-dir kept)" in added.stdout
    image = dashboard("agents", "add", "submission-7", "--image", "learner/lf:7", data_dir=tmp_path)
    assert image.returncode == 0, image.stderr
    listed = json.loads(dashboard("agents", "list", "--json", data_dir=tmp_path).stdout)
    assert listed == [
        {"id": "baseline", "kind": "command", "image": None, "command": ["python3", "agent.py", "--data-dir", "kept"],
         "env": ["LOG", "X"], "mounts": [], "source": "database"},
        {"id": "submission-7", "kind": "docker", "image": "learner/lf:7", "command": None, "env": [],
         "mounts": [], "source": "database"}]
    text = dashboard("agents", "list", data_dir=tmp_path).stdout
    assert "baseline" in text and "learner/lf:7" in text


def test_bad_declarations_are_refused_with_the_reason(tmp_path):
    cases = [
        (("agents", "add", "x"), "give --image IMAGE [-- ARGS...] or -- COMMAND [ARGS...]"),
        (("agents", "add", "Bad Name", "--", "cmd"), "name: String should match pattern"),
        (("agents", "add", "envy", "--env", "NOEQUALS", "--", "cmd"), "--env 'NOEQUALS': give KEY=VALUE"),
        (("agents", "add", "sneaky", "--env", "AIDONODE_DATA_IN=/etc/passwd", "--", "cmd"), "set by the console"),
    ]
    for args, message in cases:
        result = dashboard(*args, data_dir=tmp_path)
        assert result.returncode != 0 and message in result.stderr, (args, result.stderr)
    assert dashboard("agents", "add", "dup", "--", "cmd", data_dir=tmp_path).returncode == 0
    again = dashboard("agents", "add", "dup", "--image", "i", data_dir=tmp_path)
    assert again.returncode != 0 and "an agent 'dup' is already declared" in again.stderr
    assert [a["id"] for a in json.loads(dashboard("agents", "list", "--json", data_dir=tmp_path).stdout)] == ["dup"]


def test_experiments_check_names_the_problem(tmp_path):
    bad = tmp_path / "oops.toml"
    bad.write_text('id = "oops"\ntitle = "x"\nmap = "loop"\nduration_s = 0\n')
    result = dashboard("experiments", "check", str(bad), data_dir=tmp_path / "data")
    assert result.returncode != 0
    assert f"{bad}: duration_s: Input should be greater than 0; robots: Field required" in result.stderr


def test_http_cannot_declare_an_agent(make_app, accounts_for):
    app = make_app()
    tokens = accounts_for(app)
    client = app.test_client()
    resp = client.post("/api/autolab/agents", json={"name": "evil", "command": ["sh", "-c", "id"]},
                       headers={"Authorization": f"Bearer {tokens['admin']}"})
    assert resp.status_code in (404, 405)
    listed = client.get("/api/autolab/agents", headers={"Authorization": f"Bearer {tokens['admin']}"})
    assert listed.status_code == 200 and listed.get_json() == []
