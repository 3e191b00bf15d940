"""The import rules of ARCHITECTURE.md hold (import-linter contracts in pyproject.toml), and a
package that imports a core internal breaks them."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

from helpers import BROKEN, ROOT

LINT_IMPORTS = Path(sys.executable).with_name("lint-imports")


def lint_imports(cwd: Path, extra_path: Path | None = None) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    if extra_path is not None:
        env["PYTHONPATH"] = os.pathsep.join([str(extra_path), env.get("PYTHONPATH", "")])
    return subprocess.run([str(LINT_IMPORTS), "--config", str(ROOT / "pyproject.toml"), "--no-cache"],
                          cwd=cwd, env=env, capture_output=True, text=True, timeout=120)


def test_the_project_keeps_its_import_rules():
    result = lint_imports(ROOT)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "0 broken" in result.stdout and "Packages import only dashboard.api" in result.stdout


def test_a_package_importing_a_core_internal_breaks_the_rule(tmp_path):
    # The same contracts over the bundled packages plus one that imports dashboard.state:
    # `packages` is a namespace package, so tmp_path/packages/ joins the project's.
    shutil.copytree(BROKEN / "leaky_import", tmp_path / "packages" / "leaky_import")
    result = lint_imports(tmp_path, extra_path=tmp_path)
    assert result.returncode != 0
    assert "Packages import only dashboard.api of the project BROKEN" in result.stdout
    assert "packages.leaky_import.hooks -> dashboard.state (l.2)" in result.stdout
    assert "packages.core" not in result.stdout  # only the leaky package is named


def test_the_loaders_check_reads_from_dashboard_import_forms(tmp_path):
    from dashboard.cms.loader import internal_imports

    (tmp_path / "good.py").write_text("from dashboard import api\nfrom dashboard.api import hookimpl\n")
    (tmp_path / "bad.py").write_text("from dashboard import api, state\nimport dashboard.auth\n")
    assert internal_imports(tmp_path) == ["bad.py:1: imports dashboard.state", "bad.py:2: imports dashboard.auth"]
