"""The docs name what the code has: options, settings, manifest fields, hooks, events, routes."""

import re

from helpers import HELLO, ROOT

from dashboard.cms import hookspecs
from dashboard.cms.manifest import Manifest, Page, Permission
from dashboard.config import Config
from dashboard.core_settings import CoreSettings

DOCS = ROOT / "docs"


def text(name):
    return (DOCS / name).read_text()


def test_configuration_doc_lists_every_option():
    doc = text("configuration.md")
    missing = [f for f in [*Config.model_fields, *CoreSettings.model_fields] if f"`{f}`" not in doc]
    assert missing == []


def test_packages_doc_lists_every_manifest_field_and_hook():
    doc = text("packages.md")
    fields = [*Manifest.model_fields, *Page.model_fields, *Permission.model_fields]
    assert [f for f in fields if f"`{f}`" not in doc] == []
    hooks = [n for n in dir(hookspecs) if n.startswith("dashboard_")]
    assert hooks and [h for h in hooks if f"`{h}(" not in doc] == []


def test_realtime_doc_lists_every_event(app):
    from dashboard.state import EXTENSION

    doc = text("realtime.md")
    socketio = app.extensions[EXTENSION].socketio
    for ns_name, ns in socketio.server.namespace_handlers.items():
        assert f"Namespace `{ns_name}`" in doc
        for event in ns.handlers():
            assert f"`{event}`" in doc, (ns_name, event)


def test_rest_doc_lists_every_core_route(app):
    doc = text("rest.md")
    missing = []
    for rule in app.url_map.iter_rules():
        if rule.rule.startswith("/api/core/") or rule.rule in ("/healthz", "/api/openapi.json"):
            path = re.sub(r"<(?:\w+:)?(\w+)>", r"{\1}", rule.rule)
            for method in rule.methods - {"HEAD", "OPTIONS"}:
                if f"`{method} {path}`" not in doc:
                    missing.append(f"{method} {path}")
    assert missing == []


def test_example_package_is_the_one_the_docs_describe():
    assert (HELLO / "package.toml").is_file()
    assert "docs/examples/hello" in text("packages.md") or "examples/hello" in text("packages.md")


def test_robot_agent_doc_lists_every_option_and_link_kind():
    from robot_agent.cli import parser
    from robot_link.protocol import KINDS

    doc = text("robot-agent.md")
    options = [a.option_strings[-1] for a in parser()._actions if a.option_strings and a.dest != "help"]
    assert options and [o for o in options if o not in doc] == []
    link_doc = text("robot-link.md")
    assert [k for k in KINDS if f"`{k}`" not in link_doc] == []


def test_package_docs_list_every_setting_and_route():
    from packages.diagnostics.settings import Settings as DiagnosticsSettings
    from packages.ide.hooks import Settings as IdeSettings

    for doc, model in (("diagnostics.md", DiagnosticsSettings), ("ide.md", IdeSettings)):
        body = text(doc)
        assert [f for f in model.model_fields if f"`{f}`" not in body] == [], doc


def test_robot_link_doc_names_every_module_of_the_contract():
    import pkgutil

    import robot_link

    modules = [m.name for m in pkgutil.iter_modules(robot_link.__path__)]
    doc = text("robot-link.md")
    assert {"protocol", "addresses", "tokens", "host"} <= set(modules)
    assert [m for m in modules if f"`robot_link.{m}`" not in doc] == []


def test_packages_doc_describes_every_public_api_name():
    import dashboard.api
    from dashboard.robots.handle import Robot

    doc = text("packages.md")
    assert [n for n in dashboard.api.__all__ if f"`{n}" not in doc] == []
    members = [n for n in [*Robot.__annotations__, *vars(Robot)] if not n.startswith("_")]
    assert "subscribe" in members and [n for n in members if f"`{n}" not in doc] == []
    assert "Threading rule" in doc
