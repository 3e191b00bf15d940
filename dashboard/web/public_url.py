"""Absolute URLs handed to people elsewhere (an embed link pasted into a course page)."""

from __future__ import annotations

from flask import has_request_context, request, url_for

from ..state import state


def external_url(endpoint: str, **values) -> str:
    """From the configured ``public_url`` (the dashboard's root as people reach it), never from
    the request's Host header, which the client chooses. Without one: the request's own URL."""
    base = state().config.public_url
    if not base:
        return url_for(endpoint, _external=True, **values)
    path = url_for(endpoint, **values)
    root = request.script_root if has_request_context() else ""
    if root and path.startswith(root):  # public_url already ends with any prefix
        path = path[len(root):]
    return base.rstrip("/") + path
