"""``dashboard autolab ...``: what only the lab's admin does, on the lab's machine."""

from __future__ import annotations

import json
from pathlib import Path

import click

from .agents import parse_env
from .definitions import json_schema, load_file


@click.group()
def autolab():
    """The Autolab console: agents and experiment definitions."""


@autolab.group()
def agents():
    """Declare the agents jobs may run (AIDO agents: an image or a local command)."""


@agents.command("add", context_settings={"ignore_unknown_options": True})
@click.argument("name")
@click.option("--image", default=None, help="A Docker image on this machine (nothing is pulled)")
@click.option("--env", "env_pairs", multiple=True, metavar="K=V", help="Set a variable for the agent (repeatable)")
@click.argument("command", nargs=-1, type=click.UNPROCESSED)
@click.pass_obj
def agents_add(package, name, image, env_pairs, command):
    """Declare agent NAME: `--image IMAGE [-- ARGS...]` (a Docker image on this machine, and the
    container's command), or `-- COMMAND [ARGS...]` (run with the AIDO FIFO variables
    AIDONODE_DATA_IN and AIDONODE_DATA_OUT set)."""
    from .hooks import consoles

    try:
        spec = consoles[package.id].add_agent(name, image, list(command) or None, parse_env(list(env_pairs)), "cli")
    except ValueError as exc:  # AgentError; the app imported this package afresh, so not by class
        raise click.ClickException(str(exc)) from exc
    what = " ".join([spec.image] * (spec.kind == "docker") + (spec.command or []))
    click.echo(f"added agent {spec.name} ({spec.kind}: {what})")


@agents.command("list")
@click.option("--json", "as_json", is_flag=True)
@click.pass_obj
def agents_list(package, as_json):
    """List the declared agents (the lab file's and the database's)."""
    from .hooks import consoles

    try:
        found = [a.public() for a in consoles[package.id].agents().values()]
    except Exception as exc:
        raise click.ClickException(str(exc)) from exc
    if as_json:
        click.echo(json.dumps(found))
        return
    for a in found:
        what = " ".join([a["image"]] * (a["kind"] == "docker") + (a["command"] or []))
        click.echo(f"{a['id']:24} {a['kind']:8} {a['source']:9} {what}")


@agents.command("remove")
@click.argument("name")
@click.pass_obj
def agents_remove(package, name):
    """Remove an agent declared with `agents add` (queued jobs keep their copy)."""
    from .hooks import consoles

    if not consoles[package.id].store.remove_agent(name):
        raise click.ClickException(f"no agent {name!r} in the database")
    click.echo(f"removed agent {name}")


@autolab.group()
def experiments():
    """Experiment definitions."""


@experiments.command("check")
@click.argument("path", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.pass_obj
def experiments_check(package, path):
    """Validate a definition file (name it <id>.toml)."""
    try:
        experiment = load_file(path)
    except ValueError as exc:  # DefinitionError
        raise click.ClickException(str(exc)) from exc
    click.echo(f"{path}: ok ({experiment.id}: {experiment.title})")


@experiments.command("schema")
@click.pass_obj
def experiments_schema(package):
    """Print the JSON schema of definition files."""
    click.echo(json.dumps(json_schema(), indent=2))


@autolab.command("evaluate")
@click.option("--server", required=True, help="The challenges server's URL")
@click.option("--token-file", required=True, type=click.Path(exists=True, dir_okay=False, path_type=Path),
              help="File with this evaluator's token for the challenges server")
@click.option("--dashboard", "dashboard_url", default="http://127.0.0.1:8000", show_default=True,
              help="The dashboard that serves this lab")
@click.option("--dashboard-token-file", required=True, type=click.Path(exists=True, dir_okay=False, path_type=Path),
              help="File with an API token of an operator of that dashboard")
@click.option("--name", default="autolab", show_default=True, help="This evaluator's name for the server")
@click.option("--once", is_flag=True, help="Take at most one job, then stop")
@click.option("--poll", default=10.0, show_default=True, help="Seconds between asking for work")
@click.pass_obj
def evaluate(package, server, token_file, dashboard_url, dashboard_token_file, name, once, poll):
    """Take jobs from a challenges server, run them in this lab, report the results."""
    import time

    from .evaluator import Endpoint, Evaluator, check_server_url

    try:
        server, dashboard_url = check_server_url(server), check_server_url(dashboard_url)
    except ValueError as exc:
        raise click.BadParameter(str(exc)) from None
    challenges = Endpoint(server, {"X-Messaging-Token": token_file.read_text().strip()})
    lab = Endpoint(dashboard_url, {"Authorization": f"Bearer {dashboard_token_file.read_text().strip()}"})
    evaluator = Evaluator(challenges, lab, name, log=click.echo)
    while True:
        try:
            taken = evaluator.take()
            if taken is not None:
                evaluator.run(taken)
            elif once:
                click.echo("no job to take")
        except (OSError, RuntimeError) as exc:  # a server away for a while is no reason to stop
            click.echo(f"evaluator: {exc}" + ("" if once else f"; trying again in {poll:g} s"), err=True)
            if once:
                raise SystemExit(1) from None
        if once:
            return
        time.sleep(poll)
