"""Errors: JSON ``{"error": {...}}`` with the right status for API clients, a page for people."""

from __future__ import annotations

import logging
from urllib.parse import urlencode

from flask import jsonify, make_response, redirect, render_template, request, url_for
from flask_limiter.errors import RateLimitExceeded
from flask_wtf.csrf import CSRFError
from werkzeug.exceptions import HTTPException

from ..auth.permissions import AccessDenied, ReauthRequired, Unauthenticated
from ..errors import DomainError, error_body

log = logging.getLogger("dashboard.web")


def wants_json() -> bool:
    if request.path.startswith("/api/") or request.path == "/healthz":
        return True
    if request.headers.get("Authorization", "").startswith("Bearer "):
        return True
    best = request.accept_mimetypes.best_match(["text/html", "application/json"])
    return best == "application/json" and request.accept_mimetypes[best] > request.accept_mimetypes["text/html"]


def error_response(status: int, code: str, message: str, details=None):
    if wants_json():
        body = {"error": {"code": code, "message": message, "status": status}}
        if details is not None:
            body["error"]["details"] = details
        resp = jsonify(body)
        resp.status_code = status
        return resp
    return render_template("error.html", status=status, code=code, message=message), status


def _next_param() -> str:
    return request.full_path.rstrip("?") if request.method == "GET" else "/"


def register(app) -> None:
    @app.errorhandler(DomainError)
    def _domain_error(exc: DomainError):
        body = error_body(exc)
        log.info("%s %s -> %s %s: %s", request.method, request.path, body["status"], body["code"], body["message"])
        return error_response(body["status"], body["code"], body["message"], body.get("details"))

    @app.errorhandler(AccessDenied)
    def _denied(exc: AccessDenied):
        log.info("%s %s refused: %s (%s)", request.method, request.path, exc.code, exc.permission)
        if not wants_json() and request.method == "GET":
            if isinstance(exc, ReauthRequired):
                return redirect(url_for("shell.reauth") + "?" + urlencode({"next": _next_param()}))
            if isinstance(exc, Unauthenticated):
                return redirect(url_for("shell.login") + "?" + urlencode({"next": _next_param()}))
        return error_response(exc.status, exc.code, exc.message)

    @app.errorhandler(CSRFError)
    def _csrf(exc: CSRFError):
        log.warning("CSRF check failed for %s %s: %s", request.method, request.path, exc.description)
        return error_response(400, "csrf_failed", f"CSRF check failed: {exc.description}")

    @app.errorhandler(RateLimitExceeded)
    def _rate(exc: RateLimitExceeded):
        log.warning("rate limit hit for %s %s from %s", request.method, request.path, request.remote_addr)
        resp = error_response(429, "rate_limited", f"too many attempts; limit is {exc.description}")
        return resp

    @app.errorhandler(HTTPException)
    def _http(exc: HTTPException):
        code = (exc.name or "error").lower().replace(" ", "_")
        resp = make_response(error_response(exc.code or 500, code, exc.description or exc.name))
        for name, value in exc.get_headers():  # a 405's Allow, for one
            if name.lower() != "content-type":
                resp.headers[name] = value
        return resp

    @app.errorhandler(Exception)
    def _unexpected(exc: Exception):
        log.exception("unhandled error on %s %s", request.method, request.path)
        return error_response(500, "internal_error", "an internal error occurred; it has been logged")
