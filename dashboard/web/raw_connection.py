"""Serving a response on the client's connection directly (the camera's MJPEG fan-out writes
every viewer's socket from one thread).

Both servers of ``dashboard serve`` hand the WSGI app the client's socket: gunicorn as
``gunicorn.socket`` (the production server), Werkzeug as ``werkzeug.socket`` (``--dev``).
Elsewhere ``client_socket()`` is None and the view streams a normal response.

After a view has written its response itself, the server must write nothing more on the
connection and not reuse it: the WSGI call ends with the exception each server treats as "the
connection is done, close it quietly" (the same ones simple-websocket and python-engineio
raise after a WebSocket). gunicorn's threaded worker closes the connection when the app
raises StopIteration before starting a response; Werkzeug when it raises ConnectionError.
tests/serving/test_library_contracts.py fails if either server stops doing so."""

from __future__ import annotations

import socket

from flask import Response, request

SOCKET_KEYS = ("gunicorn.socket", "werkzeug.socket")


def environ_socket(environ) -> tuple[str, socket.socket] | tuple[None, None]:
    """(key, socket) of the client's connection in a WSGI environ, or (None, None)."""
    for key in SOCKET_KEYS:
        sock = environ.get(key)
        if sock is not None:
            return key, sock
    return None, None


def client_socket() -> socket.socket | None:
    """The current request's client socket, when the server lets a view write it itself."""
    return environ_socket(request.environ)[1]


def end_without_response(environ) -> None:
    """Tell the server the connection was served (and closed or handed over) by the app."""
    if "gunicorn.socket" in environ:
        raise StopIteration()  # gthread: "Closing connection", nothing written
    raise ConnectionError("served directly by the view")  # Werkzeug closes the connection quietly


class _ServedDirectly(Response):
    def __call__(self, environ, start_response):
        end_without_response(environ)


def served_directly() -> Response:
    """What a view returns after it wrote (and finished) the response on ``client_socket()``
    itself: the server then writes nothing more on that connection."""
    return _ServedDirectly()
