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


# -- docs/deploy.md: every command it shows is one the code accepts ------------------------------

def code_blocks(doc: str, *langs: str) -> list[str]:
    return [body for lang, body in re.findall(r"```(\w*)\n(.*?)```", doc, re.S) if lang in langs]


def command_lines(doc: str, program: str) -> list[list[str]]:
    """The words after ``program`` on each command line of the doc's shell and unit blocks
    (continuation lines joined, comments and systemd's ${VAR} put aside)."""
    import shlex

    found = []
    for block in code_blocks(doc, "", "sh", "ini"):
        for line in block.replace("\\\n", " ").splitlines():
            line = re.sub(r"(^|\s)#.*", "", line)
            line = re.sub(r"\$\{\w+\}", "8001", line)
            match = re.search(rf"(?:^\s*|/bin/){re.escape(program)}\s+(.*)", line)  # a command, not an argument
            if match:
                found.append(shlex.split(match.group(1)))
    return found


def test_deploy_doc_dashboard_commands_parse_with_the_cli():
    """Each `dashboard ...` line of deploy.md is parsed by the real command line (options,
    choices, ranges), without running it; and every `dashboard serve` option is described."""
    import click

    from dashboard.cli import main, serve

    doc = text("deploy.md")
    lines = command_lines(doc, "dashboard")
    assert any(words[0] == "serve" for words in lines) and any(words[:2] == ["users", "add"] for words in lines)
    for words in lines:
        command, name, args = main, "dashboard", list(words)
        while isinstance(command, click.Group):
            name = args.pop(0)
            command = command.commands[name]  # a core command (KeyError: the doc names another)
        command.make_context(name, args)  # raises on an unknown option or a bad value
    options = [o for p in serve.params if isinstance(p, click.Option) for o in p.opts if o.startswith("--")]
    assert [o for o in options if o != "--help" and f"`{o}" not in doc] == []


def test_deploy_doc_server_settings_table_is_the_code():
    """The table's option, environment variable and default of every server setting."""
    import click

    from dashboard.cli import serve
    from dashboard.config import Config
    from dashboard.server import ServerSettings

    doc = text("deploy.md")
    rows = {m[0]: (m[1], m[2].strip()) for m in re.findall(r"^\| `(--[\w-]+)` \| `(DASHBOARD_\w+)`[^|]*\| ([^|]+) \|",
                                                             doc, re.M)}
    by_option = {p.opts[0]: p for p in serve.params if isinstance(p, click.Option)}
    fields = ServerSettings.__dataclass_fields__
    assert {f"--{f.replace('_', '-')}" for f in fields} <= set(rows)
    for option, (env, default) in rows.items():
        field = option[2:].replace("-", "_")
        if field in fields:
            assert by_option[option].envvar == env, option
            assert default == str(getattr(ServerSettings, field)), option
        else:  # an app setting: DASHBOARD_<SETTING> of the configuration
            assert env == f"DASHBOARD_{field.upper()}" and field in Config.model_fields, option
            assert Config.model_fields[field].default == (1 << 20) and default == "1 MiB", option


def test_deploy_doc_robot_agent_commands_parse():
    from robot_agent.cli import parser

    lines = command_lines(text("deploy.md"), "robot-agent")
    assert any("--tls-cert" in words for words in lines)
    for words in lines:
        parser().parse_args(words)  # SystemExit on an unknown option or a bad choice


def test_deploy_doc_settings_files_are_valid_settings():
    """Each settings.toml of deploy.md validates as the dashboard's configuration (fingerprints
    shortened with ... in the doc stand for real ones)."""
    import tomllib

    from dashboard.config import Config

    blocks = code_blocks(text("deploy.md"), "toml")
    assert len(blocks) >= 2
    for block in blocks:
        block = re.sub(r'"sha256:[0-9a-f]*\.\.\.[0-9a-f]*"', '"sha256:' + "0" * 64 + '"', block)
        values = tomllib.loads(block)
        Config.model_validate({**values, "data_dir": "/nonexistent"})  # extra keys are refused


def test_deploy_doc_nginx_is_the_tested_one():
    """The scaled-out nginx configuration of deploy.md is the one tests/scaleout runs, apart from
    what the doc says differs: TLS and the name, the cookie's Secure and SameSite, X-Upstream;
    the one-process configuration proxies as it does."""
    import ast

    tree = ast.parse((ROOT / "tests" / "scaleout" / "cluster.py").read_text())
    tested = next(n.value.value for n in tree.body if isinstance(n, ast.Assign) and n.targets[0].id == "UPSTREAM")
    tested = tested.format(cookie="dashboard_node", a=8001, b=8002, port=443)

    def statements(conf: str) -> list[str]:
        conf = re.sub(r"#.*", "", conf)
        parts = [" ".join(p.split()) for p in re.split(r"(?<=[;{}])", conf)]
        return [p for p in parts if p]

    blocks = code_blocks(text("deploy.md"), "nginx")
    scaled = [b for b in blocks if "upstream dashboards" in b]
    single = [b for b in blocks if "upstream" not in b]
    assert len(scaled) == 1 and len(single) == 1
    cookie = "Secure; HttpOnly; SameSite=None"
    assert cookie in scaled[0] and "listen 443 ssl;" in scaled[0]
    doc = [s for s in statements(scaled[0].replace(cookie, "HttpOnly; SameSite=Lax"))
           if not s.startswith(("listen ", "server_name "))]
    assert doc == [s for s in statements(tested) if not s.startswith(("listen ", "add_header X-Upstream"))]
    proxying = [s for s in statements(single[0]) if s.startswith(("proxy_", "client_", "map "))]
    assert len(proxying) >= 8 and [s for s in proxying if not s.startswith("proxy_pass") and s not in doc] == []


def test_deploy_doc_names_what_run_dev_and_the_image_use():
    doc = text("deploy.md")
    script = (ROOT / "scripts" / "run-dev.sh").read_text()
    variables = re.findall(r"^(\w+)=\$\{\1:-", script, re.M) + ["DEV"]
    assert "BACKEND" in variables and [v for v in variables if f"`{v}`" not in doc and f"`{v}=" not in doc] == []
    dockerfile = (ROOT / "Dockerfile").read_text()
    for command in ("make vendor && docker build -t robot-dashboard .",
                    "docker run --network host -v rd-data:/data -e ROBOT=$(hostname) robot-dashboard"):
        assert command in doc and command in dockerfile


def test_deploy_doc_describes_the_workers_malloc_tuning():
    import inspect

    from dashboard import server

    doc = text("deploy.md")
    code = inspect.getsource(server)
    assert server.MALLOC_ARENAS == 2 and "at most **two arenas**" in doc
    assert f"**fixed mmap threshold of {server.MMAP_THRESHOLD >> 10} KiB**" in doc
    for variable in ("MALLOC_ARENA_MAX", "MALLOC_MMAP_THRESHOLD_", "GLIBC_TUNABLES"):
        assert f"`{variable}" in doc and f'"{variable}' in code, variable
    assert '"Soak"' in doc and "## Soak" in (ROOT / "bench" / "RESULTS.md").read_text()


def test_deploy_doc_paths_and_names_exist():
    """Files and code names deploy.md sends an operator to."""
    from dashboard.cms import registry
    from packages.teleop.hooks import Settings as TeleopSettings

    doc = text("deploy.md")
    paths = set(re.findall(r"(?<![\w/.-])((?:docs|bench|tests|scripts|dashboard)/[\w./-]*\w)", doc))
    assert "tests/serving/test_slow_loris.py" in paths
    assert sorted(p for p in paths if not (ROOT / p).exists()) == []
    assert "`SETTINGS_POLL_S` in dashboard/cms/registry.py" in doc and registry.SETTINGS_POLL_S == 1.0
    default = TeleopSettings.model_fields["lease_timeout_s"].default
    assert f"`lease_timeout_s` (default {default:g} s)" in doc


def test_deploy_doc_describes_the_worker_that_serves(tmp_path):
    from dashboard.config import load_config
    from dashboard.gunicorn_worker import HEAD_TIMEOUT_S, HeadFirstThreadWorker
    from dashboard.server import ServerSettings, gunicorn_options

    doc = text("deploy.md")
    options = gunicorn_options(load_config(tmp_path), ServerSettings())
    assert options["worker_class"] == f"{HeadFirstThreadWorker.__module__}.{HeadFirstThreadWorker.__name__}"
    assert options["workers"] == 1 and "one worker" in doc
    assert f"after {HEAD_TIMEOUT_S:g} s (`HEAD_TIMEOUT_S` in dashboard/gunicorn_worker.py) is answered 408" in doc
