"""Hooks of the LTI package: its tables, the tool service, its routes and its command line."""

from __future__ import annotations

import weakref
from pathlib import Path

from dashboard.api import attach_robot, detach_robot, hookimpl

from .learner_robots import LearnerRobots
from .settings import Settings
from .store import MIGRATIONS
from .tool import Tool

HERE = Path(__file__).resolve().parent
tools: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()  # Package -> its Tool (one per app)
learner_robots: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()  # Package -> its practice robots


@hookimpl
def dashboard_migrations(package):
    return MIGRATIONS


@hookimpl
def dashboard_settings_model(package):
    return Settings


def tool_of(package) -> Tool:
    if package not in tools:
        tools[package] = Tool(package.db, package.data_dir, HERE / "exercises")
    return tools[package]


@hookimpl
def dashboard_setup(package):
    from flask import current_app

    from .views import create_api, create_mount

    tool = tool_of(package)
    # the idle watcher's thread works in this app's context: the app's own bound app_context,
    # taken through the proxy (a thread of its own has no current app)
    learners = LearnerRobots(package.data_dir / "robots", lambda: package.settings, attach_robot, detach_robot,
                             current_app.app_context)
    ended = learners.sweep()  # practice robots of a dashboard process that died without stopping them
    if ended:
        package.log.warning("ended %d practice robots left by a dashboard that stopped: %s", len(ended), ended)
    learner_robots[package] = learners
    package.add_mount(create_mount(tool, package, learners))
    package.add_blueprint(create_api(tool, package, learners))


@hookimpl
def dashboard_page_context(package, page):
    from flask import url_for

    from .views import tool_urls

    tool = tool_of(package)
    found, errors = tool.exercises()
    return {"platforms": tool.store.platforms(), "tool": tool_urls(),
            "exercises": sorted(found.values(), key=lambda e: e.id),
            "exercise_errors": errors, "urls": {"platforms": url_for("lti.list_platforms")}}


@hookimpl
def dashboard_cli_commands(package):
    from .cli import lti

    return [lti]


@hookimpl
def dashboard_shutdown(package):
    tools.pop(package, None)
    learners = learner_robots.pop(package, None)
    if learners is not None:
        learners.stop_all()  # nothing outlives the dashboard
