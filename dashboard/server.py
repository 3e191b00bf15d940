"""``dashboard serve``: build the app, print the first-run setup URL, serve until stopped.

The production server is gunicorn with its threaded worker (gthread): one worker process,
because Socket.IO sessions, robot links and camera fan-outs live in one process, and many
threads, because every WebSocket, MJPEG viewer and long-poll holds one for as long as it lasts
(a thread is started only when all others are busy, so the limit costs nothing while idle);
a connection gets a thread only once its request head has arrived whole, so slow clients hold
none (``dashboard/gunicorn_worker.py``). The app is built in the worker, and nothing of it runs in the master, which only restarts the
worker if it dies: ``serve`` hands the validated configuration to a fresh interpreter that
runs gunicorn's arbiter alone (``dashboard/server_master.py``, by exec: same process, same PID),
so the master does not keep the command line's click, pydantic and pydantic-settings (about
14 MiB of RSS on a robot, bench/footprint.py). ``--dev`` serves on Werkzeug's development
server instead, in the command's own process.

The worker tunes glibc's malloc as it starts (``tune_malloc``), because with glibc's defaults
a worker serving camera frames kept growing (bench/soak.py, bench/RESULTS.md "Soak"): at most
two arenas (with one arena per thread, up to 8 per core, memory freed by one request thread
serves only the threads of its arena), and a fixed mmap threshold of 32 KiB (a camera frame
then gets its own mapping, given back when freed, instead of leaving holes in the heap that
the next, slightly larger frame does not fit).

Stopping (SIGTERM, or Ctrl-C): the robots are stopped before anything else, in the worker's
signal handler itself; then gunicorn stops accepting, the Socket.IO clients are disconnected
and the packages shut down, requests in flight get up to ``graceful_timeout`` to finish, and
the database is closed last."""

from __future__ import annotations

import ctypes
import gc
import logging
import os
import pickle
import signal
import socket
import sys
import tempfile
import threading
import time
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # not at run time: the master process never loads the configuration's pydantic
    from .config import Config

log = logging.getLogger("dashboard")


@dataclass(frozen=True)
class ServerSettings:
    """The production server's settings (docs/deploy.md explains each)."""

    threads: int = 512  # concurrent requests, long-lived ones included (WebSockets, MJPEG viewers)
    timeout: int = 30  # s: the worker is restarted if its main loop is stuck this long
    graceful_timeout: int = 8  # s: after SIGTERM, for requests in flight (below Docker's 10 s)
    keepalive: int = 5  # s: an idle HTTP/1.1 connection is kept this long for its next request
    limit_request_line: int = 4094  # bytes of "GET /path?query HTTP/1.1" (longer: 414)
    limit_request_fields: int = 100  # header fields per request (more: 431)
    limit_request_field_size: int = 8190  # bytes per header field (larger: 431)

    @property
    def worker_connections(self) -> int:
        """Open connections at most: the busy ones (threads) and as many idle kept-alive ones."""
        return 2 * self.threads


DISCONNECT_WAIT_S = 2.0  # at SIGTERM, for engine.io to close every client before the packages stop
MALLOC_ARENAS = 2  # glibc malloc arenas of the worker: the main one and one for all threads
MMAP_THRESHOLD = 32 << 10  # bytes: a block this large or larger is mapped on its own
# mallopt's parameter numbers, from glibc's <malloc.h>
M_MMAP_THRESHOLD = -3
M_ARENA_MAX = -8


def tune_malloc() -> dict[str, bool]:
    """The worker's malloc settings, set as it starts, before its threads: which were set here."""
    return {"arenas": limit_malloc_arenas(), "mmap_threshold": fix_mmap_threshold()}


def freeze_start_up_objects() -> int:
    """Move the objects made so far out of the cyclic garbage collector's sight, after collecting
    the garbage among them (it is freed, not frozen for good). How many are frozen. Done twice:
    - in gunicorn's master just before it forks the worker, as Python's ``gc.freeze``
      documentation advises for a fork without exec: the worker's collections then leave the
      headers of what it inherited unwritten, so those pages stay shared with the master
      (bench/footprint.py, robot install, smoke: PSS summed 1.8-2.6 MiB lower, USS 3-4 MiB);
    - in the worker once it is ready (modules, routes, schemas: most of the process's): a full
      collection then walks only what was made since; without this one paused every thread for
      50-80 ms about once in 300 drive commands while 50 viewers watched (bench/teleop_latency.py)."""
    gc.collect()
    gc.freeze()
    return gc.get_freeze_count()


def limit_malloc_arenas(arenas: int = MALLOC_ARENAS) -> bool:
    """At most ``arenas`` glibc malloc arenas in this process, from now on (mallopt M_ARENA_MAX,
    as the MALLOC_ARENA_MAX variable does at a process's start); before its threads start.
    Nothing if the operator chose a limit (MALLOC_ARENA_MAX, or GLIBC_TUNABLES; read by glibc at
    start) or the C library is not glibc (musl has no arenas). True if the limit was set here."""
    chosen = "MALLOC_ARENA_MAX" in os.environ or "arena_max" in os.environ.get("GLIBC_TUNABLES", "")
    if chosen or not _is_glibc():
        return False
    return ctypes.CDLL(None).mallopt(M_ARENA_MAX, arenas) == 1


def fix_mmap_threshold(threshold: int = MMAP_THRESHOLD) -> bool:
    """Blocks of ``threshold`` bytes or more get their own mapping, unmapped when freed (mallopt
    M_MMAP_THRESHOLD). glibc's threshold is dynamic by default: it rises to the size of the
    largest mapped block freed, so camera frames (tens of KiB) soon come from the heap, whose
    holes the next frames do not fill. Nothing if the operator chose one (MALLOC_MMAP_THRESHOLD_,
    or GLIBC_TUNABLES) or the C library is not glibc. True if it was set here."""
    chosen = "MALLOC_MMAP_THRESHOLD_" in os.environ or "mmap_threshold" in os.environ.get("GLIBC_TUNABLES", "")
    if chosen or not _is_glibc():
        return False
    return ctypes.CDLL(None).mallopt(M_MMAP_THRESHOLD, threshold) == 1


LOG_FORMAT = "%(asctime)s %(levelname)s %(name)s: %(message)s"


def configure_logging(level: str) -> None:
    """The dashboard's log lines on stderr (the command's process, and the worker)."""
    logging.basicConfig(level=level.upper(), format=LOG_FORMAT)


def _is_glibc() -> bool:
    try:
        return (os.confstr("CS_GNU_LIBC_VERSION") or "").startswith("glibc")
    except (ValueError, OSError):  # not a GNU system
        return False


def base_url(config: Config) -> str:
    if config.public_url:
        return config.public_url.rstrip("/")
    return f"http://{_host_port(config)}"


def _host_port(config: Config) -> str:
    host = f"[{config.host}]" if ":" in config.host else config.host
    return f"{host}:{config.port}"


def _build(config: Config):
    """The app, ready to serve: what ``serve`` prints first, then the robot links start."""
    from .web.socketio_import import import_socketio_server

    import_socketio_server()  # first: without engine.io's client libraries (requests: ~5 MiB)
    from .app import create_app
    from .auth import setup_link
    from .state import EXTENSION

    app = create_app(config)
    st = app.extensions[EXTENSION]
    for pkg in st.registry.all_described():
        if pkg["state"] == "error":
            log.warning("package %s is disabled: %s", pkg["id"], pkg["error"])
    url = base_url(config)
    print(f"robot-dashboard listening on {url}/ (data in {config.data_dir})", flush=True)
    token = setup_link.issue(st.db)
    if token:
        print("No admin account exists yet. Open this single-use link to create one:", flush=True)
        print(f"  {url}/setup?token={token}", flush=True)
    return app, st


def _start_robots(st) -> None:
    st.robots.start()
    for link in st.robots.links:
        print(f"connecting to robot agent at {link.address}", flush=True)


class _Shutdown:
    """The stop sequence of one serving process, each step once, in order."""

    def __init__(self, app, st):
        self.app, self.st = app, st
        # re-entrant: a signal handler can run stop_robots on the main thread while that thread
        # is already in it (a second SIGTERM, SIGINT); the nested call then returns at once
        self._robots_lock = threading.RLock()
        self._robots_done = False
        self.terminating = False
        self._rest: threading.Thread | None = None

    def stop_robots(self) -> None:
        """First of all: no command reaches a robot once this returns."""
        with self._robots_lock:
            if not self._robots_done:
                self._robots_done = True
                self.st.robots.stop()
                print("robot links closed (robots stopped)", file=sys.stderr, flush=True)

    def end_sessions(self) -> None:
        """After the robots: the Socket.IO clients are told to go and the packages end what they
        serve (camera streams, proxied IDEs...), so that long-lived requests finish quickly."""
        if self._rest is None:
            self._rest = threading.Thread(target=self._end_sessions, name="shutdown", daemon=True)
            self._rest.start()

    def _end_sessions(self) -> None:
        # engine.io's disconnect waits until each client's writer thread has sent the close; a
        # client whose connection was ending at that moment has no writer left, and the wait
        # never returns (seen at SIGTERM with a camera watcher), so it is bounded: the packages'
        # shutdown, which ends the camera streams, must not wait on it
        disconnecting = threading.Thread(target=self._disconnect_clients, name="disconnect", daemon=True)
        disconnecting.start()
        disconnecting.join(DISCONNECT_WAIT_S)
        if disconnecting.is_alive():
            print(f"Socket.IO clients disconnected, but for one still closing after {DISCONNECT_WAIT_S} s",
                  file=sys.stderr, flush=True)
        with self.app.app_context():  # package hooks may use their services (robots, settings)
            self.st.registry.shutdown()

    def _disconnect_clients(self) -> None:
        try:
            self.st.socketio.server.eio.disconnect()  # every client of this process
            print("Socket.IO clients disconnected", file=sys.stderr, flush=True)
        except Exception:
            log.exception("disconnecting the Socket.IO clients failed")

    def finish(self) -> None:
        """Last: after the server stopped serving."""
        self.stop_robots()
        if self._rest is None:
            self._end_sessions()
        else:
            self._rest.join(10)
        self.st.db.dispose()
        print("robot-dashboard stopped", file=sys.stderr, flush=True)


# -- production: gunicorn ------------------------------------------------------------------------

def gunicorn_options(config: Config, settings: ServerSettings) -> dict:
    """Every gunicorn setting ``serve`` uses (its own defaults for all others)."""
    debug = config.log_level == "debug"
    return {
        "bind": [_host_port(config)],
        "workers": 1,  # Socket.IO sessions and robot links live in one process (scale-out: docs/deploy.md)
        "worker_class": "dashboard.gunicorn_worker.HeadFirstThreadWorker",  # gthread, heads read first
        "threads": settings.threads,
        "worker_connections": settings.worker_connections,
        "timeout": settings.timeout,
        "graceful_timeout": settings.graceful_timeout,
        "keepalive": settings.keepalive,
        "limit_request_line": settings.limit_request_line,
        "limit_request_fields": settings.limit_request_fields,
        "limit_request_field_size": settings.limit_request_field_size,
        # X-Forwarded-* are trusted only as the dashboard's proxy_fix setting says, never by gunicorn
        "forwarded_allow_ips": "",
        "control_socket_disable": True,  # no control socket under $HOME: the process is stopped by signals
        "loglevel": "debug" if debug else config.log_level,
        "errorlog": "-",
        "accesslog": "-" if debug else None,  # as before: access lines only with --log-level debug
        "proc_name": "robot-dashboard",
    }


def _gunicorn_app(options: dict, config_pickle: bytes):
    """gunicorn with ``options``; its worker builds the app from the pickled, validated Config."""
    from gunicorn.app.base import BaseApplication

    class DashboardServer(BaseApplication):
        """gunicorn, configured here and not from files or GUNICORN_CMD_ARGS."""

        shutdown: _Shutdown | None = None

        def load_config(self):
            for name, value in options.items():
                self.cfg.set(name, value)
            self.cfg.set("post_fork", self._worker_started)
            self.cfg.set("post_worker_init", self._worker_ready)
            self.cfg.set("worker_int", self._worker_interrupted)
            self.cfg.set("worker_exit", self._worker_exit)
            self.cfg.set("pre_fork", self._worker_forking)

        def load(self):  # in the worker process
            config = pickle.loads(config_pickle)  # dashboard.config, pydantic: in the worker only
            configure_logging(config.log_level)
            app, st = _build(config)
            self.shutdown = _Shutdown(app, st)
            return app

        def _worker_forking(self, arbiter, worker):  # in the master
            freeze_start_up_objects()

        def _worker_started(self, arbiter, worker):  # in the worker, before the app and its threads
            tune_malloc()
            worker.log.debug("worker %s: %d objects inherited frozen from the master", worker.pid,
                             gc.get_freeze_count())

        def _worker_ready(self, worker):
            shutdown = self.shutdown
            gunicorn_term = signal.getsignal(signal.SIGTERM)  # the worker's: stop accepting, finish requests

            def on_term(signum, frame):
                if shutdown.terminating:  # a second SIGTERM (from the group and from the master): once is enough
                    return
                shutdown.terminating = True
                shutdown.stop_robots()  # before anything else
                gunicorn_term(signum, frame)
                shutdown.end_sessions()

            signal.signal(signal.SIGTERM, on_term)
            signal.siginterrupt(signal.SIGTERM, False)  # as gunicorn has it: requests' system calls go on
            _start_robots(shutdown.st)
            from .health import note_frozen

            note_frozen(freeze_start_up_objects())

        def _worker_interrupted(self, worker):  # SIGINT/SIGQUIT: gunicorn exits at once after this
            if self.shutdown is not None:
                self.shutdown.stop_robots()

        def _worker_exit(self, arbiter, worker):
            if self.shutdown is not None:
                self.shutdown.finish()
                _exit_despite_stuck_requests()

    return DashboardServer()


def _exit_despite_stuck_requests(grace_s: float = 1.0) -> None:
    """The worker's request threads are not daemons, and Python waits for them at exit: a
    request still streaming after the graceful timeout (a viewer, a proxied WebSocket) would
    keep the process until the master kills it. Everything the process owns is closed by now."""
    deadline = time.monotonic() + grace_s
    for thread in threading.enumerate():
        if thread is not threading.current_thread() and not thread.daemon:
            thread.join(max(0.0, deadline - time.monotonic()))
    stuck = [t.name for t in threading.enumerate() if t is not threading.current_thread() and not t.daemon and t.is_alive()]
    if stuck:
        log.warning("%d thread(s) still running at exit, ending them: %s", len(stuck), ", ".join(stuck))
        logging.shutdown()
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(0)


# -- development: Werkzeug -----------------------------------------------------------------------

def _serve_dev(config: Config) -> None:
    from werkzeug.serving import WSGIRequestHandler

    from .web.access_log import AccessLogFilter

    class NoDelayHandler(WSGIRequestHandler):
        """No Nagle delay: a Socket.IO binary event is two WebSocket frames, and a camera part
        is several writes; with Nagle each would wait for the peer's delayed ACK (~40 ms)."""

        def setup(self):
            super().setup()
            try:
                self.connection.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            except OSError:
                pass  # not TCP

    app, st = _build(config)
    print("development server (--dev): Werkzeug, not for production; "
          "`dashboard serve` without --dev runs gunicorn", flush=True)
    shutdown = _Shutdown(app, st)

    def _stop(signum, _frame):
        shutdown.stop_robots()  # before anything else
        raise SystemExit(0)

    signal.signal(signal.SIGTERM, _stop)
    logging.getLogger("werkzeug").addFilter(AccessLogFilter())  # no colour codes, polls once a minute
    _start_robots(st)
    try:
        # --dev only (issue 18 keeps it for development and the benches' side-by-side runs);
        # serve() without --dev, make run and the Docker image run gunicorn
        st.socketio.run(app, host=config.host, port=config.port, allow_unsafe_werkzeug=True,
                        log_output=config.log_level == "debug", use_reloader=False,
                        request_handler=NoDelayHandler)
    except (KeyboardInterrupt, SystemExit):
        pass
    finally:
        shutdown.finish()


def serve(config: Config, settings: ServerSettings | None = None, dev: bool = False) -> None:
    if dev:
        _serve_dev(config)
        return
    settings = settings or ServerSettings()
    log.debug("server settings: %s", asdict(settings))
    _exec_master(gunicorn_options(config, settings), pickle.dumps(config))


def _exec_master(options: dict, config_pickle: bytes) -> None:
    """Become gunicorn's master in a fresh interpreter (``os.execv``: this process, its PID,
    signals and output stay), handing it the options and the validated configuration in an
    unlinked file on an inherited descriptor (not in argv or the environment: the
    configuration can hold the secret key and database passwords)."""
    handover = tempfile.TemporaryFile()
    pickle.dump((options, config_pickle), handover)
    handover.flush()
    handover.seek(0)
    os.set_inheritable(handover.fileno(), True)
    sys.stdout.flush()
    sys.stderr.flush()
    # -P and a file, not -m: nothing of the working directory goes on sys.path (a dashboard/
    # folder there would be imported instead of this one)
    master = os.path.join(os.path.dirname(os.path.abspath(__file__)), "server_master.py")
    os.execv(sys.executable, [sys.executable, "-P", master, str(handover.fileno())])


def run_master(handover_fd: int) -> None:
    """In the exec'd interpreter: read the handover, then run gunicorn until it stops. Only the
    options and the configuration's bytes are read here; the worker unpickles the config."""
    with os.fdopen(handover_fd, "rb") as handover:
        options, config_pickle = pickle.load(handover)
    _gunicorn_app(options, config_pickle).run()
