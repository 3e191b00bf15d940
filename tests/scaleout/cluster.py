"""The scaled-out dashboard the tests run against (see conftest.py): what it is made of, its
nginx configuration and settings, and how a test talks to it through nginx."""

from __future__ import annotations

import os
import signal
from dataclasses import dataclass, field
from pathlib import Path

import requests
import socketio
from servers import AgentProcess, LiveServer

from services import Nginx, Postgres, Redis

RELAY = Path(__file__).resolve().parent / "relay"
ROBOT = "testbot"
LEASE_TIMEOUT_S = 5  # the smallest the teleop settings allow: the failover test waits it out
NODE_COOKIE = "dashboard_node"  # which process a browser sticks to (nginx sets it; a test picks it)

# The nginx configuration of docs/deploy.md ("Scaled-out course setup"), with test ports and
# without the cookie's Secure attribute (the test serves plain HTTP on loopback).
UPSTREAM = """\
    map $http_upgrade $connection_upgrade {{ default upgrade; "" close; }}
    map $cookie_{cookie} $dashboard_sticky {{ "" $remote_addr; default $cookie_{cookie}; }}
    map $cookie_{cookie} $dashboard_node_cookie {{
        "" "{cookie}=$request_id; Path=/; HttpOnly; SameSite=Lax";
        default "";
    }}
    upstream dashboards {{
        hash $dashboard_sticky consistent;
        server 127.0.0.1:{a} max_fails=1 fail_timeout=10s;
        server 127.0.0.1:{b} max_fails=1 fail_timeout=10s;
    }}
    upstream dashboard_primary {{
        server 127.0.0.1:{a};
    }}
    server {{
        listen 127.0.0.1:{port};
        client_max_body_size 2m;
        proxy_http_version 1.1;
        proxy_set_header Upgrade $http_upgrade;
        proxy_set_header Connection $connection_upgrade;
        proxy_set_header Host $http_host;
        proxy_set_header X-Forwarded-For $proxy_add_x_forwarded_for;
        proxy_set_header X-Forwarded-Proto $scheme;
        proxy_read_timeout 1h;
        proxy_buffering off;
        proxy_next_upstream error timeout;
        add_header Set-Cookie $dashboard_node_cookie always;
        add_header X-Upstream $upstream_addr always;  # the tests' view of where nginx sent it
        location / {{
            proxy_pass http://dashboards;
        }}
        # the packages that run things on their machine live in the primary process only
        location ~ ^/(api/|embed/)?(autolab|ide)(/|$) {{
            proxy_pass http://dashboard_primary;
        }}
    }}
"""


@dataclass
class Cluster:
    root: Path
    postgres: Postgres
    redis: Redis
    agent: AgentProcess
    a: LiveServer
    b: LiveServer
    nginx: Nginx
    url: str
    database_url: str = ""
    tokens: dict[str, str] = field(default_factory=dict)
    clients: list = field(default_factory=list)

    def route_to(self, server: LiveServer) -> str:
        """A value of the node cookie that nginx sends to ``server``."""
        port = f"127.0.0.1:{server.port}"
        for i in range(200):
            value = f"n{i}"
            resp = requests.get(self.url + "/healthz", cookies={NODE_COOKIE: value}, timeout=5)
            if resp.headers.get("X-Upstream") == port:
                return value
        raise AssertionError(f"no cookie value routes to {port}")

    def sio(self, role: str, namespace: str, via: LiveServer) -> socketio.Client:
        """A Socket.IO client through nginx, stuck to ``via`` (long-polling first, then the
        WebSocket upgrade: both must reach the same process)."""
        client = socketio.Client(reconnection=False)
        client.connect(self.url, namespaces=[namespace], auth={"token": self.tokens[role]},
                       headers={"Cookie": f"{NODE_COOKIE}={self.route_to(via)}"}, wait_timeout=10)
        self.clients.append(client)
        return client

    def state(self, via: LiveServer) -> dict:
        resp = requests.get(f"{self.url}/api/teleop/{ROBOT}/state", timeout=5,
                            headers={"Authorization": f"Bearer {self.tokens['viewer']}"},
                            cookies={NODE_COOKIE: self.route_to(via)})
        assert resp.status_code == 200, resp.text
        return resp.json()


def call(client: socketio.Client, event: str, data, namespace: str = "/teleop"):
    """A Socket.IO event and its answer (the teleop namespace unless told)."""
    return client.call(event, data, namespace=namespace, timeout=10)


def speed(cluster: Cluster) -> float:
    """How fast the robot moves, as B reports it."""
    return abs((cluster.state(via=cluster.b)["measured"] or {}).get("v") or 0.0)


def driver_and_asker(cluster: Cluster, driver: str = "op1", asker: str = "op2") -> tuple:
    """``driver`` joined through A and holding the lease, ``asker`` joined through B and refused
    it (so its request for control waits): the two clients, and the asker's refusal."""
    driving = cluster.sio(driver, "/teleop", via=cluster.a)
    asking = cluster.sio(asker, "/teleop", via=cluster.b)
    assert call(driving, "join", {"robot": ROBOT})["ok"]
    assert call(asking, "join", {"robot": ROBOT})["ok"]
    assert call(driving, "acquire", {"robot": ROBOT})["ok"]
    held = call(asking, "acquire", {"robot": ROBOT})
    assert held["ok"] is False and held["error"]["code"] == "lease_held", held
    return driving, asking, held


PRIMARY_ONLY = ["autolab", "ide"]  # their job runner and services run in the primary process (A)


def settings_toml(database_url: str, redis: Redis, agent: AgentProcess, primary: bool) -> str:
    """No secret_key: the processes share the one kept in the database."""
    disabled = [] if primary else PRIMARY_ONLY
    return f"""\
disabled_packages = {disabled!r}
database_url = "{database_url}"
message_queue = "{redis.url(0)}"
rate_limit_storage = "{redis.url(1)}"
robots = ["{agent.address}"]
robot_token_file = "{agent.token_file}"

[proxy_fix]
x_for = 1
x_proto = 1

[packages.teleop]
lease_timeout_s = {LEASE_TIMEOUT_S}
"""


def kill(server: LiveServer) -> None:
    """The process dies at once (no shutdown of its own): SIGKILL to its whole group."""
    os.killpg(server.proc.pid, signal.SIGKILL)
    server.proc.wait(timeout=10)
