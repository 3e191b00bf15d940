"""A non-editable install carries the shell's templates, static files and bundled packages."""

import subprocess
import sys
import zipfile

from helpers import ROOT


def test_wheel_contains_shell_and_bundled_packages_and_runs(tmp_path):
    wheels = tmp_path / "wheels"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
                    "-w", str(wheels), str(ROOT)], check=True, capture_output=True, timeout=300)
    wheel = next(wheels.glob("robot_dashboard-*.whl"))
    names = set(zipfile.ZipFile(wheel).namelist())
    for needed in ["dashboard/_data/templates/base.html", "dashboard/_data/static/shell.css",
                   "dashboard/_data/static/vendor/socket.io.min.js", "dashboard/_data/packages/core/package.toml",
                   "dashboard/_data/packages/core/hooks.py", "robot_agent/cli.py"]:
        assert needed in names, needed
    assert not [n for n in names if "__pycache__" in n]
    target = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(target), str(wheel)],
                   check=True, capture_output=True, timeout=300)
    script = (
        "import dashboard.paths as p, sys; assert '_data' in str(p.TEMPLATES_DIR), p.TEMPLATES_DIR\n"
        "from dashboard.app import create_app; from dashboard.config import load_config\n"
        f"app = create_app(load_config({str(tmp_path / 'data')!r}))\n"
        "c = app.test_client(); r = c.get('/login'); assert r.status_code == 200 and b'Log in' in r.data\n"
        "assert c.get('/static/shell.css').status_code == 200\n"
        "assert c.get('/static/vendor/socket.io.min.js').status_code == 200\n"
        "print('installed ok')\n"
    )
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120,
                         env={"PYTHONPATH": str(target), "PATH": "/usr/bin:/bin", "HOME": str(tmp_path)},
                         cwd=tmp_path)
    assert out.returncode == 0 and "installed ok" in out.stdout, out.stderr
