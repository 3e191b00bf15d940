"""The REST API against its own OpenAPI document, with schemathesis: for every operation,
generated requests (valid and not) as an admin never get a server error, and every answer has
a documented status, content type and body schema. As an admin (everything is reached) and as a
viewer (most is refused: the refusals are documented too).

Bounded: a few examples per operation, derandomized (the same cases on every run), and a
wall-clock cap per role (pytest-timeout)."""

from __future__ import annotations

import shutil

import pytest
import schemathesis
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis.errors import Unsatisfiable
from schemathesis.checks import (content_type_conformance, not_a_server_error, response_schema_conformance,
                                 status_code_conformance)

from helpers import HELLO, PASSWORD, cli
from servers import LiveServer

EXAMPLES_PER_OPERATION = 5
WALL_CLOCK_S = 300
CHECKS = [not_a_server_error, status_code_conformance, content_type_conformance, response_schema_conformance]


@pytest.fixture(scope="module")
def api(tmp_path_factory):
    data = tmp_path_factory.mktemp("schemathesis")
    shutil.copytree(HELLO, data / "packages" / HELLO.name)
    # The budget is the per-user REST rate limit's: this test is one user sending many requests.
    (data / "settings.toml").write_text("[packages.core]\napi_requests_per_minute = 100000\n")
    made = {}
    for role in ("admin", "viewer"):
        assert cli("users", "add", role, "--role", role, data_dir=data, input=PASSWORD + "\n").returncode == 0
        out = cli("tokens", "create", "--user", role, "--name", "schemathesis", data_dir=data)
        assert out.returncode == 0, out.stderr
        made[role] = out.stdout.strip().splitlines()[-1]
    server = LiveServer(data)
    yield server, made
    server.stop()


def _operations(url: str):
    for result in schemathesis.openapi.from_url(url + "/api/openapi.json").get_all_operations():
        yield result.ok()  # an operation the document describes wrongly fails here


@pytest.mark.slow
@pytest.mark.timeout(WALL_CLOCK_S)
@pytest.mark.parametrize("role", ["admin", "viewer"])
def test_every_operation_answers_as_documented(api, role):
    server, tokens = api
    headers = {"Authorization": f"Bearer {tokens[role]}"}
    failures, ran = [], 0
    for operation in _operations(server.url):
        for mode in schemathesis.GenerationMode:  # valid requests, then invalid ones
            @settings(max_examples=EXAMPLES_PER_OPERATION, deadline=None, derandomize=True, database=None,
                      phases=[Phase.explicit, Phase.generate], suppress_health_check=list(HealthCheck))
            @given(case=operation.as_strategy(generation_mode=mode))
            def call(case):
                case.call_and_validate(base_url=server.url, headers=headers, checks=CHECKS, timeout=20)

            try:
                call()
            except Unsatisfiable:  # nothing to make invalid: no parameters, no body
                continue
            except (Exception, BaseExceptionGroup) as exc:  # noqa: BLE001 - all are reported at the end
                failures.append(f"{operation.label} ({mode.value}): {exc}")
            ran += 1
    assert ran > 50  # the document has every route of the bundled packages
    assert failures == [], "\n\n".join(failures)
