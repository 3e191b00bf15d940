"""The console: one lab's parts put together (definitions, agents, jobs, the lab, the runner)."""

from __future__ import annotations

import logging
import time
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING

from .jobs import JobError, Jobs
from .lab import Lab
from .rerun_viewer import Viewer
from .labconfig import LabConfig, LabConfigError
from .runner import Runner
from .store import Store

if TYPE_CHECKING:  # loaded where they are first used: an idle dashboard needs none of them (issue 18)
    from .agents import AgentSpec
    from .definitions import Experiment
    from .metrics_service import JobMetrics

log = logging.getLogger("dashboard.pkg.autolab")


class Console:
    def __init__(self, package):
        self.package = package
        self.store = Store(package.db)
        self.lab_config = LabConfig(package.data_dir / "lab.toml")
        # the lab's robots are the configured ones: an agent another package started for its own
        # use (an LTI learner's practice robot) is not the lab's to run experiments on
        self.lab = Lab(lambda: [link for link in package.robots.links if not link.attached] if package.robots else [])
        self.jobs = Jobs(self.store, self.experiments, self.agents)
        self.jobs_dir = package.data_dir / "jobs"
        self.viewer = Viewer(package.data_dir / "rerun-home")
        self.runner: Runner | None = None
        self._lock_handle = None
        self._cache: tuple[tuple, dict] | None = None

    @cached_property
    def metrics(self) -> JobMetrics:
        from .metrics_service import JobMetrics

        return JobMetrics(self.store, self.jobs_dir, self.lab.map)

    @property
    def experiments_dir(self) -> Path:
        return self.package.data_dir / "experiments"

    # -- definitions ----------------------------------------------------------------------------
    def experiments(self) -> dict[str, Experiment]:
        """Bundled definitions and this lab's own (``<package data>/experiments/*.toml``);
        read again when a file changes. Raises JobError (422) naming every bad file."""
        from .definitions import BUNDLED_DIR, DefinitionsInvalid, load_all

        folders = [BUNDLED_DIR, self.experiments_dir]
        key = tuple((str(p), p.stat().st_mtime_ns) for f in folders if f.is_dir() for p in sorted(f.glob("*.toml")))
        if self._cache is None or self._cache[0] != key:
            try:
                self._cache = (key, load_all(folders))
            except DefinitionsInvalid as exc:
                raise JobError(422, "invalid_definitions", "experiment definitions are invalid; none is loaded",
                               details=exc.errors) from exc
        return self._cache[1]

    def experiments_error(self) -> list[str] | None:
        try:
            self.experiments()
        except JobError as exc:
            return exc.details
        return None

    # -- agents ---------------------------------------------------------------------------------
    def agents(self) -> dict[str, AgentSpec]:
        from .agents import make_spec

        try:
            found = self.lab_config.agents()
        except LabConfigError as exc:
            raise JobError(422, "invalid_lab_file", str(exc)) from exc
        for row in self.store.agents():
            if row["name"] not in found:
                found[row["name"]] = make_spec(name=row["name"], kind=row["kind"], image=row["image"],
                                               command=row["command"], env=row["env"], source="database")
        return dict(sorted(found.items()))

    def add_agent(self, name: str, image: str | None, command: list[str] | None, env: dict[str, str], by: str) -> AgentSpec:
        from .agents import AgentError, make_spec

        if not image and not command:
            raise AgentError("give --image IMAGE [-- ARGS...] or -- COMMAND [ARGS...]")
        spec = make_spec(name=name, kind="docker" if image else "command", image=image, command=command or None, env=env)
        if name in self.agents():
            raise AgentError(f"an agent {name!r} is already declared")
        self.store.add_agent(spec.name, spec.kind, spec.image, spec.command, spec.env, by, time.time())
        return spec

    # -- running --------------------------------------------------------------------------------
    def start_runner(self, lock_handle) -> None:
        """Recover what a previous run left, then take jobs (only the process holding the lab's lock)."""
        if lock_handle is None:
            log.warning("another dashboard runs this lab's jobs; this one only shows them")
            self.runner = False  # looked, and it is not ours
            return
        self._lock_handle = lock_handle
        interrupted = self.jobs.recover()
        if interrupted:
            log.warning("jobs %s were interrupted by a restart: host-error; stopping the robots", interrupted)
            from . import agents

            agents.remove_containers(self.package.settings, None)
            self.lab.stop_all_when_online()
        from flask import current_app

        self.runner = Runner(current_app.app_context(), self.jobs, self.lab, lambda: self.package.settings, self.lab_config,
                             self.package.data_dir)
        self.runner.start()

    def stop(self) -> None:
        self.viewer.stop()
        if self.runner:
            self.runner.stop()
        if self._lock_handle is not None:
            self._lock_handle.close()
