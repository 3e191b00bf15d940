"""Socket.IO's background tasks on kept threads (dashboard/web/handler_threads.py): the pool on its
own, and a real python-socketio server and client showing that events come through it."""

import contextvars
import logging
import threading
import time

import pytest
import socketio
from flask import Flask
from werkzeug.serving import make_server

from dashboard.web.handler_threads import HandlerThreads
from dashboard.web.realtime import DashboardSocketIO


def wait_for(predicate, timeout=10.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.01)
    return predicate()


def run_one(pool, target, *args):
    task = pool.start_background_task(target, *args)
    task.join(10)
    assert not task.is_alive()
    return task


def test_a_finished_tasks_thread_runs_the_next():
    pool, names = HandlerThreads(), []
    run_one(pool, lambda: names.append(threading.current_thread().name))
    assert wait_for(lambda: pool.waiting() == 1)
    run_one(pool, lambda: names.append(threading.current_thread().name))
    assert names[0] == names[1] and names[0].startswith("socketio-task")


def test_a_task_that_waits_does_not_hold_up_the_next():
    pool, release, ran = HandlerThreads(), threading.Event(), threading.Event()
    blocked = pool.start_background_task(release.wait, 10)
    run_one(pool, ran.set)  # no thread was waiting: it got a new one at once
    assert ran.is_set() and blocked.is_alive()
    release.set()
    blocked.join(10)
    assert not blocked.is_alive()


def test_a_failing_task_is_logged_and_its_thread_serves_on(caplog):
    pool, names = HandlerThreads(), []

    def fail():
        names.append(threading.current_thread().name)
        raise RuntimeError("boom")

    with caplog.at_level(logging.ERROR, logger="dashboard.realtime"):
        run_one(pool, fail)
    assert "background task failed" in caplog.text and "boom" in caplog.text
    assert wait_for(lambda: pool.waiting() == 1)
    run_one(pool, lambda: names.append(threading.current_thread().name))
    assert names[0] == names[1]


def test_each_task_starts_with_a_fresh_context():
    pool, seen = HandlerThreads(), []
    var = contextvars.ContextVar("var", default="unset")
    run_one(pool, var.set, "from the first task")
    assert wait_for(lambda: pool.waiting() == 1)
    run_one(pool, lambda: seen.append(var.get()))
    assert seen == ["unset"]


def test_an_idle_thread_ends():
    pool = HandlerThreads(idle_s=0.2, name="idle-test")
    run_one(pool, lambda: None)
    name = f"{pool.name}-1"
    assert wait_for(lambda: not any(t.name == name for t in threading.enumerate()))
    assert pool.waiting() == 0
    ran = threading.Event()
    run_one(pool, ran.set)  # a new thread then
    assert ran.is_set()


def test_many_tasks_at_once_all_run():
    pool, done, lock = HandlerThreads(), {}, threading.Lock()

    def work(i):
        time.sleep(0.01)
        with lock:
            done[i] = threading.current_thread().name

    for batch in (range(50), range(50, 100)):
        tasks = [pool.start_background_task(work, i) for i in batch]
        for task in tasks:
            task.join(10)
        assert wait_for(lambda: pool.waiting() >= 1)
    assert sorted(done) == list(range(100))
    assert set(done[i] for i in range(50)) & set(done[i] for i in range(50, 100))  # the kept threads again


@pytest.fixture
def socketio_server():
    """A real python-socketio server (threading mode) made by DashboardSocketIO, on Werkzeug."""
    app = Flask(__name__)
    sio = DashboardSocketIO(async_mode="threading", logger=False, engineio_logger=False)
    release = threading.Event()

    @sio.on("where")
    def where(data=None):
        return threading.current_thread().name

    @sio.on("hold")
    def hold(data=None):
        release.wait(10)
        return "released"

    sio.init_app(app)
    server = make_server("127.0.0.1", 0, app, threaded=True)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{server.server_port}", release
    release.set()
    server.shutdown()
    thread.join(10)


def test_events_run_on_the_kept_threads(socketio_server):
    """Fails if python-socketio stops starting event handlers through its server's
    start_background_task (DashboardSocketIO's pool would then be bypassed)."""
    url, _ = socketio_server
    client = socketio.Client(reconnection=False)
    client.connect(url, transports=["polling"], wait_timeout=5)
    try:
        first = client.call("where", timeout=5)
        time.sleep(0.2)  # the first event's thread is waiting again
        second = client.call("where", timeout=5)
        assert first.startswith("socketio-task") and first == second
    finally:
        client.disconnect()


def test_an_event_still_runs_while_another_waits(socketio_server):
    url, release = socketio_server
    client = socketio.Client(reconnection=False)
    client.connect(url, transports=["polling"], wait_timeout=5)
    try:
        answers = []
        client.emit("hold", callback=answers.append)
        assert client.call("where", timeout=5).startswith("socketio-task")  # not held behind "hold"
        assert answers == []
        release.set()
        assert wait_for(lambda: answers == ["released"])
    finally:
        client.disconnect()
