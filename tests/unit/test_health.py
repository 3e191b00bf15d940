"""The dashboard process's own health figures."""

import socket

from dashboard.health import open_sockets


def test_open_sockets_counts_this_process_sockets_and_nothing_else(tmp_path):
    before = open_sockets()
    assert before is not None
    a, b = socket.socketpair()
    listener = socket.create_server(("127.0.0.1", 0))
    regular = open(tmp_path / "file", "w")  # an open file is no socket
    try:
        assert open_sockets() == before + 3
    finally:
        for s in (a, b, listener, regular):
            s.close()
    assert open_sockets() == before


def test_open_sockets_is_none_without_proc(tmp_path):
    assert open_sockets(str(tmp_path / "missing")) is None
