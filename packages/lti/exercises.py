"""Exercise definitions: one YAML file per exercise (``<id>.yaml``), validated against the
``Exercise`` model (its JSON schema: ``dashboard lti exercise-schema``). Bundled examples live in
the package's ``exercises/`` folder; an installation adds its own in ``<data_dir>/package-data/
lti/exercises/``, where a file with the same id replaces the bundled one."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from .pages import PageKind

EXERCISE_ID = re.compile(r"^[a-z0-9][a-z0-9_-]{0,63}$")


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


DesktopTool = Literal["terminal", "file-manager", "rviz"]  # the names packages/ide/desktop/session.py knows


class RobotSpec(Strict):
    kind: Literal["sim", "real"] = Field("sim", description="a simulated robot (default) or a real one")
    sharing: Literal["per_learner", "shared"] | None = Field(
        None, description="per_learner (the default for sim): each learner gets a simulated robot of their own, "
                          "that no other learner sees; shared (always for real): every learner of the exercise "
                          "sees one linked robot and one browser tab at a time drives it")
    name: str | None = Field(None, description="the linked robot a shared exercise uses (needed for a real "
                                               "one; a shared sim without it: the first linked robot)")

    @model_validator(mode="after")
    def _sharing(self) -> "RobotSpec":
        if self.kind == "real":
            if self.sharing == "per_learner":
                raise ValueError("a real robot is shared: one learner drives at a time (sharing: shared)")
            if not self.name:
                raise ValueError("a real robot needs the name of the linked robot (name: ...)")
        if self.sharing is None:
            self.sharing = "per_learner" if self.kind == "sim" else "shared"
        return self


class CommandCheck(Strict):
    kind: Literal["command"] = "command"
    command: list[str] = Field(min_length=1, description="run in the learner's exercise folder, without a shell")
    timeout_s: float = Field(60, gt=0, le=600)


class Grading(Strict):
    kind: Literal["pass_fail", "score_from_output"] = Field(
        "pass_fail", description="exit status 0 scores full marks; or the last output line is the score")
    maximum: float = Field(1.0, gt=0, description="the score the course receives as scoreMaximum")


class Exercise(Strict):
    id: str = Field(description="stable: part of the exercise's URL in courses")
    title: str = Field(min_length=1, max_length=200)
    instructions: str = ""
    pages: list[PageKind] = Field(min_length=1, description="what the learner gets")
    robot: RobotSpec = RobotSpec()
    check: CommandCheck | None = None
    grading: Grading = Grading()
    tools: list[DesktopTool] = Field(default_factory=lambda: ["terminal", "file-manager"],
                                     description="desktop tools to start (when the desktop page is named)")

    @field_validator("id")
    @classmethod
    def _id(cls, value: str) -> str:
        if not EXERCISE_ID.match(value):
            raise ValueError("exercise ids are 1-64 of a-z, 0-9, '_' or '-', starting with a letter or digit")
        return value


class ExerciseError(ValueError):
    pass


def load_file(path: Path) -> Exercise:
    import yaml  # here, not at load: a dashboard no course uses does not keep PyYAML (issue 18)

    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError as exc:
        raise ExerciseError(f"{path.name}: not UTF-8 text (byte {exc.start}); save the file as UTF-8") from exc
    except (OSError, yaml.YAMLError) as exc:
        raise ExerciseError(f"{path.name}: cannot read: {exc}") from exc
    try:
        exercise = Exercise.model_validate(data)
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(p) for p in first["loc"]) or "(top level)"
        raise ExerciseError(f"{path.name}: {where}: {first['msg']}") from exc
    if exercise.id != path.stem:
        raise ExerciseError(f"{path.name}: id {exercise.id!r} must match the file name {path.stem!r}")
    return exercise


def load_all(*folders: Path) -> tuple[dict[str, Exercise], list[str]]:
    """Every valid exercise (later folders win) and an error line for each invalid file."""
    found: dict[str, Exercise] = {}
    errors: list[str] = []
    for folder in folders:
        for path in sorted(folder.glob("*.yaml")) if folder.is_dir() else []:
            try:
                exercise = load_file(path)
            except ExerciseError as exc:
                errors.append(str(exc))
                continue
            found[exercise.id] = exercise
    return found, errors


def json_schema() -> dict:
    return Exercise.model_json_schema()
