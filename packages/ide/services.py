"""Declared services: what can be launched, how it starts, how it is known to be ready.

Services are data, not code: ``ide-services.toml`` files in this package and in any other
active package (a course package can add Jupyter or a simulator GUI). Each process argument is
a template filled per instance: ``{port}`` (the proxied port), ``{ports[name]}`` (extra
loopback ports), ``{socket}`` (the Unix socket to listen on, for ``listen = "unix"``),
``{display}``, ``{workspace}``, ``{instance_dir}``, ``{package_dir}`` (the declaring
package's folder), ``{ide_dir}`` (this package's folder: ``desktop/session.py`` starts a window
manager and tools), ``{base_path}`` (the proxy prefix, for services that must know it), and
``{bin[name]}`` (a required program)."""

from __future__ import annotations

import shutil
import tomllib
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

SERVICES_FILE = "ide-services.toml"
SLUG = r"^[a-z][a-z0-9_-]{0,31}$"


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Ready(_Strict):
    """One readiness check; exactly one field is set."""

    http: str | None = Field(None, description="GET this path on {port}; any answer below 500 means ready")
    tcp: str | None = Field(None, description="Name of an extra port that accepts connections")
    x11: bool = Field(False, description="The X display's socket exists")

    @model_validator(mode="after")
    def _one(self):
        if sum([self.http is not None, self.tcp is not None, self.x11]) != 1:
            raise ValueError("a readiness check sets exactly one of http, tcp, x11")
        return self


class Process(_Strict):
    argv: list[str] = Field(min_length=1)
    ready: Ready | None = None
    env: dict[str, str] = Field(default_factory=dict)


class Requirement(_Strict):
    program: str = Field(description="Looked up on PATH (or the path in the package settings)")
    hint: str = Field("", description="What to install when it is missing")


class ServiceSpec(_Strict):
    id: str = Field(pattern=SLUG)
    title: str = Field(max_length=48)
    description: str = Field("", max_length=300)
    permission: str = Field(description="Full permission name, e.g. ide.code")
    scope: Literal["user", "shared"] = Field("user", description="One instance per user, or one for everyone")
    idle_minutes: float = Field(30, gt=0, le=24 * 60)
    open_path: str = Field("/", description="Where the launch link opens, below the proxy prefix")
    ports: list[str] = Field(default_factory=list, description="Names of extra loopback ports to allocate")
    display: bool = Field(False, description="Allocate an X display number")
    requires: list[Requirement] = Field(default_factory=list)
    processes: list[Process] = Field(min_length=1)
    start_timeout_s: float = Field(60, gt=0, le=600)
    docker: bool = Field(True, description="Can run inside the configured Docker image")
    listen: Literal["tcp", "unix"] = Field(
        "tcp", description="tcp: the service listens on 127.0.0.1:{port} (its container shares the host's network); "
        "unix: on the Unix socket {socket}, and its container has no network at all (per-learner isolation)")
    workspaces: Literal["ide", "package"] = Field(
        "ide", description="ide: users' workspaces in the IDE's workspace_root; package: in the declaring package's "
        "data folder (<data_dir>/package-data/<package>/workspaces/<user>), so that package can use the files "
        "(a course package runs an exercise's check there)")
    package_dir: str = Field("", exclude=True, description="Set by the loader: the declaring package's folder")
    package_id: str = Field("", exclude=True, description="Set by the loader: the declaring package's id")

    @model_validator(mode="after")
    def _ports_known(self):
        for proc in self.processes:
            if proc.ready and proc.ready.tcp and proc.ready.tcp not in self.ports:
                raise ValueError(f"readiness port {proc.ready.tcp!r} is not in ports")
        return self


class ServicesFile(_Strict):
    service: list[ServiceSpec] = Field(default_factory=list)


class ServiceFileError(Exception):
    pass


def read_services_file(path: Path) -> list[ServiceSpec]:
    try:
        data = tomllib.loads(path.read_text())
        return ServicesFile.model_validate(data).service
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ServiceFileError(f"{path}: {exc}") from exc
    except ValidationError as exc:
        raise ServiceFileError(f"{path}: {exc.error_count()} error(s): {exc.errors()[0]['msg']} "
                               f"at {'.'.join(map(str, exc.errors()[0]['loc']))}") from exc


def discover(folders: list[tuple[str, Path]], log) -> dict[str, ServiceSpec]:
    """Every service declared by the given packages; a bad file is logged and skipped."""
    found: dict[str, ServiceSpec] = {}
    for pkg_id, folder in folders:
        path = folder / SERVICES_FILE
        if not path.is_file():
            continue
        try:
            specs = read_services_file(path)
        except ServiceFileError as exc:
            log.error("ignoring IDE services of package %s: %s", pkg_id, exc)
            continue
        for spec in specs:
            if spec.id in found:
                log.error("package %s declares IDE service %r again; keeping the first", pkg_id, spec.id)
                continue
            found[spec.id] = spec.model_copy(update={"package_dir": str(folder), "package_id": pkg_id})
    return found


def locate(program: str, overrides: dict[str, str]) -> str | None:
    """The path to run for a required program (a settings override wins), or None."""
    candidate = overrides.get(program) or program
    if "/" in candidate:
        return candidate if Path(candidate).is_file() else None
    return shutil.which(candidate)


def missing(spec: ServiceSpec, overrides: dict[str, str]) -> list[Requirement]:
    return [r for r in spec.requires if locate(r.program, overrides) is None]
