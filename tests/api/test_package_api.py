"""dashboard.api's own promises: typed errors mapped in one place, health without engine.io
internals, a support snapshot that hands out no secret."""

import json

import pytest

from dashboard import api
from dashboard.errors import error_body


@pytest.mark.parametrize("exc, status, code", [
    (api.Invalid("bad"), 422, "invalid"),
    (api.NotFound("gone", code="no_camera"), 404, "no_camera"),
    (api.Conflict("taken"), 409, "conflict"),
    (api.Forbidden("no"), 403, "forbidden"),
    (api.RateLimited("slow down"), 429, "rate_limited"),
    (api.Unavailable("later"), 503, "unavailable"),
    (api.ApiError(418, "teapot", "short and stout"), 418, "teapot"),
    (api.AccessDenied("needs x"), 403, "forbidden"),
])
def test_typed_errors_carry_their_status_and_code(exc, status, code):
    assert api.socket_error(exc) == {"ok": False, "error": {"code": code, "message": exc.message, "status": status}}


def test_any_other_exception_is_an_internal_error_whose_text_is_not_shown():
    body = error_body(RuntimeError("/etc/secret path"))
    assert body == {"code": "internal_error", "message": body["message"], "status": 500}
    assert "secret" not in body["message"]


def test_support_snapshot_hands_out_no_secret_value(make_app):
    app = make_app(secret_key="a-secret-key-only-the-dashboard-knows")
    with app.test_request_context():
        snap = api.support_snapshot()
        assert "a-secret-key-only-the-dashboard-knows" not in json.dumps(snap, default=str)
        assert snap["config"]["secret_key"] == "<redacted>"
        assert snap["redact"]("key=a-secret-key-only-the-dashboard-knows") == "key=<redacted>"


def test_server_health_counts_realtime_connections_from_the_dashboards_own_books(app):
    with app.test_request_context():
        health = api.server_health()
    assert set(health) == {"host", "process"}
    assert health["process"]["realtime_connections"] == 0
    assert health["host"]["memory"]["total"] > 0 and health["process"]["rss"] > 0
