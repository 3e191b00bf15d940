"""Running an exercise's check in the learner's exercise folder and turning it into a score."""

from __future__ import annotations

import os
import subprocess
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from dashboard.api import start_child

if TYPE_CHECKING:
    from .exercises import Exercise


OUTPUT_LIMIT = 4000


def check_environment(folder: Path) -> dict[str, str]:
    """What a check sees: a PATH and the learner's folder as HOME, never the dashboard's own
    environment (its secrets and settings), since the folder holds learner-written code."""
    return {"PATH": os.environ.get("PATH", "/usr/bin:/bin"), "HOME": str(folder), "LANG": "C.UTF-8"}


@dataclass
class CheckResult:
    passed: bool
    score: float
    maximum: float
    output: str


def run(exercise: Exercise, folder: Path) -> CheckResult:
    check, grading = exercise.check, exercise.grading
    if check is None:
        raise ValueError(f"exercise {exercise.id!r} has no check")
    folder.mkdir(parents=True, exist_ok=True)
    try:  # learner-written code: it ends with the dashboard too (start_child), never left unwatched
        proc = start_child(check.command, cwd=folder, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                           stdin=subprocess.DEVNULL, env=check_environment(folder))
    except OSError as exc:
        return CheckResult(False, 0.0, grading.maximum, f"the check could not start: {exc}")
    try:
        stdout, stderr = proc.communicate(timeout=check.timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        return CheckResult(False, 0.0, grading.maximum, f"the check took longer than {check.timeout_s:g} s")
    output = (stdout + stderr)[-OUTPUT_LIMIT:]
    passed = proc.returncode == 0
    if grading.kind == "pass_fail":
        return CheckResult(passed, grading.maximum if passed else 0.0, grading.maximum, output)
    lines = stdout.strip().splitlines()
    try:
        score = float(lines[-1]) if lines else 0.0
    except ValueError:
        return CheckResult(False, 0.0, grading.maximum, output + "\n(the last line of the output is not a score)")
    return CheckResult(passed, min(max(score, 0.0), grading.maximum), grading.maximum, output)
