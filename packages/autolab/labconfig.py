"""The lab's configuration file, ``<data_dir>/package-data/autolab/lab.toml``: what only the lab's
admin may declare, on the machine itself (never over HTTP): where each robot's AIDO endpoint
has its FIFOs, and agents that are local commands or images.

```toml
aido_fifos = "/srv/lab/fifos"            # default for every robot: <dir>/<robot>-in, -out
[robots.duckiebot2]
aido_fifos = "/srv/lab/fifos-2"
[agents.baseline]
command = ["/opt/agents/baseline/.venv/bin/python", "agent.py"]
env = { LOG_LEVEL = "info" }
[agents.submission-42]
image = "learner/lf-agent:42"
command = ["python3", "solution.py"]     # optional: the container's command
mounts = ["/srv/lab/models:/models:ro"]  # optional, the lab file only
```
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import TYPE_CHECKING

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from .lab import HostError

if TYPE_CHECKING:  # agents.py is loaded when agents are read (console.py)
    from .agents import AgentSpec


class RobotEntry(BaseModel):
    model_config = ConfigDict(extra="forbid")
    aido_fifos: Path | None = None


class AgentEntry(BaseModel):
    model_config = ConfigDict(extra="forbid")
    image: str | None = None
    command: list[str] | None = None
    env: dict[str, str] = Field(default_factory=dict)
    mounts: list[str] = Field(default_factory=list)


class LabFile(BaseModel):
    model_config = ConfigDict(extra="forbid")
    aido_fifos: Path | None = None
    robots: dict[str, RobotEntry] = Field(default_factory=dict)
    agents: dict[str, AgentEntry] = Field(default_factory=dict)


class LabConfigError(ValueError):
    pass


class LabConfig:
    def __init__(self, path: Path):
        self.path = path

    def read(self) -> LabFile:
        if not self.path.exists():
            return LabFile()
        try:
            return LabFile.model_validate(tomllib.loads(self.path.read_text(encoding="utf-8")))
        except (OSError, tomllib.TOMLDecodeError) as exc:
            raise LabConfigError(f"{self.path}: {exc}") from exc
        except ValidationError as exc:
            problems = "; ".join(f"{'.'.join(map(str, e['loc']))}: {e['msg']}" for e in exc.errors())
            raise LabConfigError(f"{self.path}: {problems}") from exc

    def agents(self) -> dict[str, AgentSpec]:
        from .agents import AgentError, make_spec

        found = {}
        for name, entry in self.read().agents.items():
            kind = "docker" if entry.image is not None else "command"
            try:
                found[name] = make_spec(name=name, kind=kind, image=entry.image, command=entry.command,
                                        env=entry.env, mounts=entry.mounts, source="lab")
            except AgentError as exc:
                raise LabConfigError(f"{self.path}: agents.{name}: {exc}") from exc
        return found

    def fifos_for(self, link) -> Path:
        """The folder of the robot's AIDO FIFOs: what the robot says, else this file."""
        described = (link.description.get("aido") or {}).get("fifos")
        if described:
            return Path(described)
        try:
            lab = self.read()
        except LabConfigError as exc:
            raise HostError(str(exc)) from exc
        entry = lab.robots.get(link.name)
        folder = (entry.aido_fifos if entry else None) or lab.aido_fifos
        if folder is None:
            raise HostError(f"robot {link.name} has no AIDO endpoint: start its agent with --aido-fifos "
                            f"and name the folder in {self.path}")
        if not (folder / f"{link.name}-in").exists():
            raise HostError(f"robot {link.name}'s AIDO endpoint is not serving in {folder} (no {link.name}-in)")
        return folder
