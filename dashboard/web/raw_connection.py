"""Serving a response on the client's connection directly (the camera's MJPEG fan-out writes
every viewer's socket from one thread). Only the built-in server (Werkzeug) offers the socket;
elsewhere ``client_socket()`` is None and the view streams a normal response."""

from __future__ import annotations

import socket

from flask import Response, request


def client_socket() -> socket.socket | None:
    """The current request's client socket, when the server lets a view write it itself."""
    return request.environ.get("werkzeug.socket")


class _ServedDirectly(Response):
    def __call__(self, environ, start_response):
        raise ConnectionError("served directly by the view")  # Werkzeug closes the connection quietly


def served_directly() -> Response:
    """What a view returns after it wrote (and finished) the response on ``client_socket()``
    itself: the server then writes nothing more on that connection."""
    return _ServedDirectly()
