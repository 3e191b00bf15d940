"""Experiment definitions: TOML files validated by one pydantic model, whose JSON schema is the
published format. A bad file is reported with its path, the field and the reason, and no
definition of that load is used (a half-loaded set of experiments is worse than none)."""

from __future__ import annotations

import math
import re
import tomllib
from enum import Enum
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

BUNDLED_DIR = Path(__file__).resolve().parent / "experiments"
ID_PATTERN = r"^[a-z][a-z0-9-]{1,47}$"


class DefinitionError(ValueError):
    """A definition file is invalid: ``str()`` names the file, the field and the reason."""

    def __init__(self, path: Path | str, problems: list[str]):
        self.path, self.problems = str(path), problems
        super().__init__(f"{path}: " + "; ".join(problems))


class DefinitionsInvalid(ValueError):
    """Some definition files are invalid; ``errors`` has one message per problem, each naming its file."""

    def __init__(self, errors: list[str]):
        self.errors = errors
        super().__init__("; ".join(errors))


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class Pose(_Strict):
    """A pose in the map frame: x east, y north (metres), yaw counter-clockwise from east."""

    x: float = Field(ge=0, description="metres from the map's west edge")
    y: float = Field(ge=0, description="metres from the map's south edge")
    yaw_deg: float = Field(0.0, ge=-360, le=360, description="heading, degrees counter-clockwise from east")

    @property
    def yaw(self) -> float:
        return math.radians(self.yaw_deg)


class Role(str, Enum):
    active = "active"
    passive = "passive"


class RobotSlot(_Strict):
    id: str = Field(pattern=r"^[a-z][a-z0-9_-]{0,31}$", description="the robot's part in the experiment")
    role: Role
    pose: Pose = Field(description="initial pose")
    passive_behaviour: Literal["parked"] | None = Field(
        None, description="what a passive robot does: 'parked' stands still for the whole episode")

    @model_validator(mode="after")
    def _behaviour_matches_role(self):
        if self.role is Role.passive and self.passive_behaviour is None:
            self.passive_behaviour = "parked"
        if self.role is Role.active and self.passive_behaviour is not None:
            raise ValueError("passive_behaviour is for passive robots only")
        return self


class Termination(_Strict):
    left_drivable_area: bool = Field(True, description="end when an active robot's centre leaves the road tiles")
    collision: bool = Field(True, description="end when two robots touch")
    not_moving_s: float | None = Field(10.0, gt=0, le=600,
                                       description="end when an active robot moved less than 2 cm for this long")
    time_limit_s: float | None = Field(None, gt=0, le=3600, description="default: the duration")


class Environment(_Strict):
    illumination: Literal["ok", "any"] = Field("ok", description="the room's lighting verdict required to start")
    max_link_latency_ms: float = Field(100.0, gt=0, le=5000, description="median robot link round trip")
    min_camera_fps: float = Field(15.0, ge=0, le=120, description="camera frames per second seen by the dashboard")
    max_camera_age_s: float = Field(0.5, gt=0, le=10, description="the newest frame is at most this old")
    min_battery_percent: float = Field(20.0, ge=0, le=100)


class Metric(_Strict):
    """One score of the challenges' lexicographic semiorder: compared in priority order, values
    closer than ``tolerance`` tie and fall through to the next metric."""

    metric: str = Field(pattern=r"^[a-z][a-z0-9_-]{1,63}$", description="a metric name, e.g. driven_lanedir_consec")
    direction: Literal["higher", "lower"]
    tolerance: float = Field(ge=0)
    statistic: Literal["median", "mean", "min", "max"] = "median"


class Experiment(_Strict):
    id: str = Field(pattern=ID_PATTERN)
    title: str = Field(min_length=1, max_length=120)
    description: str = ""
    map: str = Field(pattern=r"^[a-z][a-z0-9_-]{0,63}$", description="the lab's map name, e.g. loop")
    duration_s: float = Field(gt=0, le=3600)
    robots: list[RobotSlot] = Field(min_length=1, max_length=16)
    termination: Termination = Termination()
    environment: Environment = Environment()
    scoring: list[Metric] = Field(default_factory=list, description="in priority order")

    @field_validator("robots")
    @classmethod
    def _one_active_unique_ids(cls, robots: list[RobotSlot]):
        ids = [r.id for r in robots]
        if len(set(ids)) != len(ids):
            raise ValueError("robot ids must be unique")
        if not any(r.role is Role.active for r in robots):
            raise ValueError("at least one robot must be active")
        return robots

    @property
    def time_limit_s(self) -> float:
        return min(self.duration_s, self.termination.time_limit_s or self.duration_s)

    def summary(self) -> dict:
        return {"id": self.id, "title": self.title, "description": self.description, "map": self.map,
                "duration_s": self.duration_s,
                "robots": [{"id": r.id, "role": r.role.value, "pose": r.pose.model_dump(),
                            "passive_behaviour": r.passive_behaviour} for r in self.robots],
                "termination": self.termination.model_dump(), "environment": self.environment.model_dump(),
                "scoring": [m.model_dump() for m in self.scoring]}


def json_schema() -> dict:
    schema = Experiment.model_json_schema()
    schema["$id"] = "https://robot-dashboard/autolab/experiment.schema.json"
    schema["title"] = "Autolab experiment definition"
    return schema


def _problems(exc: ValidationError) -> list[str]:
    out = []
    for e in exc.errors():
        field = ".".join(str(p) for p in e["loc"]) or "(file)"
        out.append(f"{field}: {e['msg']}")
    return out


def load_file(path: Path) -> Experiment:
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise DefinitionError(path, [f"(file): cannot read: {exc}"]) from exc
    except tomllib.TOMLDecodeError as exc:
        raise DefinitionError(path, [f"(file): not valid TOML: {exc}"]) from exc
    try:
        experiment = Experiment.model_validate(data)
    except ValidationError as exc:
        raise DefinitionError(path, _problems(exc)) from exc
    if experiment.id != path.stem:
        raise DefinitionError(path, [f"id: must be the file's name ({path.stem!r}), not {experiment.id!r}"])
    return experiment


def load_all(folders: list[Path]) -> dict[str, Experiment]:
    """Every ``*.toml`` of ``folders`` (later folders may not reuse an id). All or nothing."""
    found: dict[str, Experiment] = {}
    where: dict[str, Path] = {}
    errors: list[str] = []
    for folder in folders:
        if not folder.is_dir():
            continue
        for path in sorted(folder.glob("*.toml")):
            if not re.match(ID_PATTERN, path.stem):
                errors.append(f"{path}: (file): the name must match {ID_PATTERN} (it is the experiment's id)")
                continue
            try:
                experiment = load_file(path)
            except DefinitionError as exc:
                errors.append(str(exc))
                continue
            if experiment.id in found:
                errors.append(f"{path}: id: {experiment.id!r} is already defined by {where[experiment.id]}")
                continue
            found[experiment.id], where[experiment.id] = experiment, path
    if errors:
        raise DefinitionsInvalid(errors)
    return found
