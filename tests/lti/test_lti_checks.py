"""An exercise's check runs learner-written code: it must not see the dashboard's environment."""

from __future__ import annotations

import sys

from helpers import ROOT

sys.path.insert(0, str(ROOT / "packages"))
from lti import checks  # noqa: E402  (a package module, imported for its pure logic)
from lti.exercises import Exercise  # noqa: E402


def exercise(code: str) -> Exercise:
    return Exercise(id="env", title="env", pages=["code"],
                    check={"command": [sys.executable, "-c", code]},
                    grading={"kind": "score_from_output", "maximum": 1})


def test_a_check_sees_none_of_the_dashboards_environment(tmp_path, monkeypatch):
    monkeypatch.setenv("DASHBOARD_SECRET_KEY", "s3cret-value")
    result = checks.run(exercise("import os; print(sorted(os.environ)); print(1)"), tmp_path / "learner")
    assert result.passed and result.score == 1.0
    assert "DASHBOARD_SECRET_KEY" not in result.output and "s3cret-value" not in result.output
    assert "'HOME'" in result.output  # the learner's folder is its home


def test_a_checks_home_is_the_learners_folder(tmp_path):
    folder = tmp_path / "learner"
    result = checks.run(exercise("import os; print(os.environ['HOME']); print(1)"), folder)
    assert str(folder) in result.output
