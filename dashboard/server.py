"""``dashboard serve``: build the app, print the first-run setup URL, serve until stopped."""

from __future__ import annotations

import logging
import signal
import socket
import sys

from werkzeug.serving import WSGIRequestHandler

from .app import create_app
from .auth import setup_link
from .config import Config
from .state import EXTENSION
from .web.access_log import AccessLogFilter

log = logging.getLogger("dashboard")


def base_url(config: Config) -> str:
    if config.public_url:
        return config.public_url.rstrip("/")
    host = f"[{config.host}]" if ":" in config.host else config.host
    return f"http://{host}:{config.port}"


class _RequestHandler(WSGIRequestHandler):
    """No Nagle delay: a Socket.IO binary event is two WebSocket frames, and a camera part is
    several writes; with Nagle each would wait for the peer's delayed ACK (~40 ms)."""

    def setup(self):
        super().setup()
        try:
            self.connection.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        except OSError:
            pass  # not TCP


def serve(config: Config) -> None:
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

    def _stop(signum, _frame):
        raise SystemExit(0)

    signal.signal(signal.SIGTERM, _stop)
    logging.getLogger("werkzeug").addFilter(AccessLogFilter())  # no colour codes, polls once a minute
    st.robots.start()
    for link in st.robots.links:
        print(f"connecting to robot agent at {link.address}", flush=True)
    try:
        st.socketio.run(app, host=config.host, port=config.port, allow_unsafe_werkzeug=True,
                        log_output=config.log_level == "debug", use_reloader=False,
                        request_handler=_RequestHandler)
    except (KeyboardInterrupt, SystemExit):
        pass
    finally:
        st.robots.stop()
        st.registry.shutdown()
        st.db.dispose()
        print("robot-dashboard stopped", file=sys.stderr, flush=True)
