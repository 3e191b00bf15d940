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
