"""The stop sequence's logic (dashboard/server.py), around fakes of what it calls: a Socket.IO
client that never finishes closing does not keep the packages from shutting down, so the
camera streams still end and the worker is not held to its graceful timeout."""

from __future__ import annotations

import threading
import time
from types import SimpleNamespace

from flask import Flask

from dashboard import server


class FakeState:
    def __init__(self, disconnect):
        self.order: list[str] = []
        self.robots = SimpleNamespace(stop=lambda: self.order.append("robots"))
        self.socketio = SimpleNamespace(server=SimpleNamespace(eio=SimpleNamespace(disconnect=disconnect)))
        self.registry = SimpleNamespace(shutdown=lambda: self.order.append("packages"))
        self.db = SimpleNamespace(dispose=lambda: self.order.append("database"))


def test_a_client_that_never_finishes_closing_does_not_hold_the_packages_shutdown(monkeypatch):
    monkeypatch.setattr(server, "DISCONNECT_WAIT_S", 0.3)
    never = threading.Event()
    st = FakeState(disconnect=lambda: never.wait(30))  # engine.io waiting on a writer that is gone
    shutdown = server._Shutdown(Flask(__name__), st)
    started = time.monotonic()
    shutdown.stop_robots()
    shutdown.end_sessions()
    shutdown.finish()
    took = time.monotonic() - started
    never.set()
    assert st.order == ["robots", "packages", "database"]
    assert took < 5, took  # the bound (0.3 s), not the disconnect's 30 s


def test_the_clients_are_disconnected_before_the_packages_shut_down(monkeypatch):
    st = None

    def disconnect():
        st.order.append("clients")

    st = FakeState(disconnect)
    shutdown = server._Shutdown(Flask(__name__), st)
    shutdown.stop_robots()
    shutdown.end_sessions()
    shutdown.finish()
    assert st.order == ["robots", "clients", "packages", "database"]
