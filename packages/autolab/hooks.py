"""Autolab: the lab page, experiment definitions, agents and durable jobs (see docs/autolab.md).
The rules are in jobs.py (a plain service), the run in workflow.py (loaded by runner.py with the
first job); the REST API (api.py), the page and the command line (cli.py) are thin adapters over
them."""

from __future__ import annotations

import fcntl
import threading

from pydantic import BaseModel, Field

from dashboard.api import hookimpl

from .console import Console
from .store import MIGRATIONS


class Settings(BaseModel):
    first_commands_timeout_s: float = Field(30, ge=2, le=600, title="An agent that sent no commands after (s) times out")
    compliance_wait_s: float = Field(3, ge=0, le=60, title="Wait up to (s) for a robot's camera rate to be measured")
    lights_ok_min: float = Field(0.5, ge=0, le=4, title="Lowest light level that is 'ok' (1 = normal room light)")
    lights_ok_max: float = Field(2.0, ge=0, le=4, title="Highest light level that is 'ok'")
    lights_tolerance: float = Field(0.05, ge=0, le=4, title="A light change larger than this invalidates an episode")
    collision_distance_m: float = Field(0.15, gt=0, le=1, title="Robots closer than this (centres, m) collide")
    placement_tolerance_m: float = Field(0.1, gt=0, le=1, title="A placed robot must be this close to its pose (m)")
    confirm_timeout_s: float = Field(600, ge=10, le=7200, title="Wait this long for the operator to confirm a placement (s)")
    docker_url: str = Field("", title="Docker engine URL for image agents (default: DOCKER_HOST or the local socket)")
    docker_memory_mb: int = Field(1024, ge=64, le=65536, title="Memory limit per agent container (MB)")
    docker_cpus: float = Field(1.0, gt=0, le=64, title="CPU limit per agent container (cores)")
    # 100 ms: the page shows the >= 10 Hz localization at its rate (bench/lab_page.py)
    page_poll_ms: int = Field(100, ge=50, le=5000, title="The lab page refreshes every (ms)")


consoles: dict[str, Console] = {}


@hookimpl
def dashboard_settings_model(package):
    return Settings


@hookimpl
def dashboard_migrations(package):
    return MIGRATIONS


@hookimpl
def dashboard_setup(package):
    from .api import create_blueprint

    console = Console(package)
    consoles[package.id] = console
    api = create_blueprint(console)
    lock = threading.Lock()

    @api.before_app_request
    def _start_runner():
        # The runner starts with the first request a serving dashboard answers, not in
        # create_app: the command line builds the same app and must never run jobs.
        if console.runner is None:
            with lock:
                if console.runner is None:
                    console.start_runner(_exclusive(package))

    package.add_blueprint(api)
    from .results_api import create_results_blueprint

    package.add_blueprint(create_results_blueprint(console))
    from .rerun_viewer import create_mount

    package.add_mount(create_mount(console.viewer, package.permission("view")))


def _exclusive(package):
    """An open file holding this lab's lock, or None when another process runs the lab."""
    handle = (package.data_dir / "runner.lock").open("w")
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        handle.close()
        return None
    return handle


@hookimpl
def dashboard_page_context(package, page):
    from flask import url_for

    from werkzeug.routing import BuildError

    console = consoles[package.id]
    try:  # the clicked robot's camera comes from the camera package, when it is active
        mjpeg = url_for("camera.mjpeg", robot="ROBOT", camera="CAMERA")
    except BuildError:
        mjpeg = None
    return {"settings": package.settings, "experiments_error": console.experiments_error(),
            "urls": {"lab": url_for("autolab.lab_view"), "experiments": url_for("autolab.list_experiments"),
                     "agents": url_for("autolab.list_agents"), "jobs": url_for("autolab.list_jobs"),
                     "estop": url_for("autolab.estop_all"), "mjpeg": mjpeg}}


@hookimpl
def dashboard_cli_commands(package):
    from .cli import autolab

    return [autolab]


@hookimpl
def dashboard_shutdown(package):
    console = consoles.pop(package.id, None)
    if console is not None:
        console.stop()
