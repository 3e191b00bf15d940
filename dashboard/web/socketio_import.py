"""Socket.IO's server, imported without the HTTP libraries of its clients.

python-socketio's package imports its clients, and python-engineio's clients import
``requests``, ``websocket`` (websocket-client) and ``aiohttp`` as they load, whenever these are
installed (``try: import requests / except ImportError: requests = None``). The dashboard only
serves Socket.IO, and on a robot ``requests`` is there for the Docker SDK alone: a started
worker carried requests, urllib3, charset_normalizer, idna and certifi (about 5 MiB RSS,
bench/footprint.py) for a client it never uses. So while flask_socketio is imported, those
three are marked not importable (``sys.modules[name] = None``, the import system's documented
marker), and the marks are removed right after: the Docker SDK, and anything else, import
them as usual later. engine.io's clients in this process then have no transport; the
dashboard's processes never run one (clients connect from other processes).

This relies on python-engineio importing them in that try/except: it is pinned in
pyproject.toml and tests/serving/test_library_contracts.py fails loudly if that changes."""

from __future__ import annotations

import sys

CLIENT_ONLY = ("requests", "websocket", "aiohttp")  # engine.io's Client and AsyncClient only


def import_socketio_server() -> list[str]:
    """Import flask_socketio (socketio and engineio with it) with ``CLIENT_ONLY`` hidden, as the
    first import of Socket.IO in this process, before its threads start. Which were hidden: none
    if Socket.IO was imported already, or a library was (then it stays as it is)."""
    if any(name in sys.modules for name in ("engineio", "socketio", "flask_socketio")):
        return []
    hidden = [name for name in CLIENT_ONLY if name not in sys.modules]
    for name in hidden:
        sys.modules[name] = None
    try:
        import flask_socketio  # noqa: F401
    finally:
        for name in hidden:
            if name in sys.modules and sys.modules[name] is None:
                del sys.modules[name]
    return hidden
