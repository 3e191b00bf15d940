"""gunicorn's master of `dashboard serve` is a fresh interpreter that runs gunicorn alone
(dashboard/server.py, _exec_master; issue 18's small footprint): the command validates the
configuration, then execs `python -P dashboard/server_master.py`, the same process. The master
has not loaded the configuration's pydantic nor the app's libraries (their native modules are
not mapped in it); the worker has, built from the handed-over configuration. A bad
configuration is still refused by the command itself, before anything listens."""

from __future__ import annotations

import subprocess
from pathlib import Path

import psutil
import requests
from helpers import ROOT
from servers import BIN, stop_group

SECRET = "handover-secret-never-in-argv-0123456789"
# native extensions of pydantic (the configuration), SQLAlchemy and MarkupSafe (Flask's Jinja)
APP_LIBRARIES = ("/pydantic_core/", "/sqlalchemy/", "/markupsafe/")


def mapped(pid: int) -> set[str]:
    maps = Path(f"/proc/{pid}/maps").read_text()
    return {marker for marker in APP_LIBRARIES if marker in maps}


def test_the_master_runs_gunicorn_alone_and_the_worker_builds_the_app(live_server):
    server = live_server("--max-request-bytes", "65536", settings=f'secret_key = "{SECRET}"\n')
    master = psutil.Process(server.proc.pid)  # the process `dashboard serve` was started as
    assert master.cmdline()[1:3] == ["-P", str(ROOT / "dashboard" / "server_master.py")], master.cmdline()
    (worker,) = master.children()
    assert mapped(master.pid) == set(), "the master loaded the configuration or the app"
    assert mapped(worker.pid) == set(APP_LIBRARIES)  # what the check looks for is there in the worker
    for proc in (master, worker):  # the configuration came through an unlinked file, not argv or environ
        assert not any(SECRET in part for part in proc.cmdline())
        assert not any(SECRET in value for value in proc.environ().values())
    # the worker serves with the handed-over configuration: the command line's body limit
    assert requests.get(server.url + "/login", timeout=5).status_code == 200
    too_big = requests.post(server.url + "/login", data=b"x" * 70_000, timeout=10,
                            headers={"Content-Type": "application/x-www-form-urlencoded"})
    assert too_big.status_code == 413


def test_a_dashboard_folder_in_the_working_directory_is_not_imported(live_server, tmp_path, monkeypatch):
    """The master is a file run with -P: `python -m` would put the working directory first on
    sys.path, and a dashboard/ folder there would be run instead of the installed dashboard."""
    shadow = tmp_path / "cwd" / "dashboard"
    shadow.mkdir(parents=True)
    (shadow / "__init__.py").write_text("raise SystemExit('the working directory was imported')\n")
    (shadow / "server.py").write_text("raise SystemExit('the working directory was imported')\n")
    monkeypatch.chdir(shadow.parent)  # the server starts here
    server = live_server()
    assert requests.get(server.url + "/login", timeout=5).status_code == 200
    assert not any("working directory was imported" in line for line in server.lines)


def test_a_bad_configuration_is_refused_before_anything_listens(tmp_path):
    data_dir = tmp_path / "data"
    data_dir.mkdir()
    (data_dir / "settings.toml").write_text("port = 99999\n")
    proc = subprocess.Popen([str(BIN / "dashboard"), "serve", "--data-dir", str(data_dir)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        out, err = proc.communicate(timeout=60)
    finally:
        stop_group(proc)  # were it to serve after all
    assert proc.returncode != 0
    assert "invalid configuration" in err and "port" in err, err
    assert "gunicorn" not in out + err
