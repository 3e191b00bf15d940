"""Typed domain errors, and the one mapping from an error to what a client is told.

Services raise these; REST (``web/errors.py``), Socket.IO (``PackageNamespace``) and the CLI
report them, each with the status and code the error carries: no transport chooses a status by
reading an exception's text.
"""

from __future__ import annotations

from typing import Any


class DomainError(Exception):
    status = 400
    code = "bad_request"

    def __init__(self, message: str, *, code: str | None = None, details: Any = None):
        super().__init__(message)
        self.message, self.details = message, details
        if code is not None:
            self.code = code


class Invalid(DomainError):
    status, code = 422, "invalid"


class NotFound(DomainError):
    status, code = 404, "not_found"


class Conflict(DomainError):
    status, code = 409, "conflict"


class Forbidden(DomainError):
    status, code = 403, "forbidden"


class RateLimited(DomainError):
    status, code = 429, "rate_limited"


class Unavailable(DomainError):
    status, code = 503, "unavailable"


def error_body(exc: Exception) -> dict[str, Any]:
    """``{code, message, status[, details]}`` for a ``DomainError`` or an ``AccessDenied`` (both
    carry their status and code); anything else is an internal error, its text not shown."""
    status, code = getattr(exc, "status", None), getattr(exc, "code", None)
    if not isinstance(status, int) or not isinstance(code, str):
        return {"code": "internal_error", "message": "an internal error occurred; it has been logged", "status": 500}
    body = {"code": code, "message": getattr(exc, "message", str(exc)), "status": status}
    details = getattr(exc, "details", None)
    if details is not None:
        body["details"] = details
    return body


def socket_error(exc: Exception) -> dict[str, Any]:
    """The reply of a Socket.IO event that failed: ``{"ok": False, "error": {...}}``."""
    return {"ok": False, "error": error_body(exc)}
