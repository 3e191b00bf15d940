"""Hooks of the LTI package: its tables, the tool service, its routes and its command line."""

from __future__ import annotations

import weakref
from pathlib import Path

from dashboard.api import hookimpl

from .store import MIGRATIONS
from .tool import Tool

HERE = Path(__file__).resolve().parent
tools: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()  # Package -> its Tool (one per app)


@hookimpl
def dashboard_migrations(package):
    return MIGRATIONS


def tool_of(package) -> Tool:
    if package not in tools:
        tools[package] = Tool(package.db, package.data_dir, HERE / "exercises")
    return tools[package]


@hookimpl
def dashboard_setup(package):
    from .views import create_api, create_mount

    tool = tool_of(package)
    package.add_mount(create_mount(tool, package))
    package.add_blueprint(create_api(tool, package))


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
