"""``dashboard lti ...``: register a course platform and print the URLs its side needs."""

from __future__ import annotations

import json

import click

from dashboard.api import DomainError

from .exercises import json_schema


def _tool(package):
    from .hooks import tool_of

    return tool_of(package)


@click.group()
def lti():
    """LTI 1.3: course platforms (Open edX, Moodle, Canvas) that launch exercises."""


def _print_urls() -> None:
    from .views import tool_urls

    urls = tool_urls()
    for key in ("login_url", "launch_url", "jwks_url"):
        click.echo(f"{key}={urls[key]}")


@lti.command("add-platform")
@click.option("--issuer", required=True, help="the platform's issuer (iss), e.g. https://moodle.example.org")
@click.option("--client-id", required=True, help="the client id the platform gave this tool")
@click.option("--deployment-id", "deployment_ids", required=True, multiple=True, help="a deployment id (repeatable)")
@click.option("--auth-login-url", required=True, help="the platform's OIDC authorization endpoint")
@click.option("--auth-token-url", required=True, help="the platform's OAuth 2 token endpoint (for grades)")
@click.option("--jwks-url", required=True, help="the platform's public keys (JWKS)")
@click.option("--learner-role", default="viewer", show_default=True, help="the role this platform's learners get")
@click.pass_obj
def add_platform(package, issuer, client_id, deployment_ids, auth_login_url, auth_token_url, jwks_url, learner_role):
    """Register a platform; prints the tool's URLs for the course's side, one per line."""
    try:
        _tool(package).add_platform(None, issuer=issuer, client_id=client_id, deployment_ids=list(deployment_ids),
                                    auth_login_url=auth_login_url, auth_token_url=auth_token_url, jwks_url=jwks_url,
                                    learner_role=learner_role)
    except DomainError as exc:
        raise click.ClickException(str(exc)) from exc
    _print_urls()


@lti.command("platforms")
@click.pass_obj
def list_platforms(package):
    """The registered platforms."""
    for p in _tool(package).store.platforms():
        click.echo(f"{p['id']}\t{p['issuer']}\t{p['client_id']}\t{','.join(p['deployment_ids'])}\t{p['learner_role']}")


@lti.command("urls")
@click.pass_obj
def urls(package):
    """The tool's URLs for a course's registration."""
    _print_urls()


@lti.command("exercise-schema")
@click.pass_obj
def exercise_schema(package):
    """The JSON schema of exercise definition files."""
    click.echo(json.dumps(json_schema(), indent=2))
