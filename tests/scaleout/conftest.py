"""A scaled-out dashboard, all real and on loopback: PostgreSQL and redis-server (Debian's), a
simulated robot agent, two ``dashboard serve`` processes A and B sharing them, and nginx in
front with sticky upstreams and WebSocket upgrades. Everything is stopped at the end."""

from __future__ import annotations

import shutil
from concurrent.futures import ThreadPoolExecutor

import pytest
from helpers import PASSWORD, cli
from servers import AgentProcess, LiveServer, free_port

from cluster import NODE_COOKIE, RELAY, ROBOT, UPSTREAM, Cluster, settings_toml
from services import Nginx, Postgres, Redis, missing_binaries


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    missing = missing_binaries()
    if missing:
        pytest.fail(f"missing {', '.join(missing)}: run `make test` (it installs Debian's nginx, "
                    "redis-server and postgresql as root)")
    root = tmp_path_factory.mktemp("cluster")
    started: list = []  # stopped in reverse order, whatever failed
    c = None
    try:
        postgres = Postgres()
        started.append(postgres)
        redis = Redis(root / "redis")
        started.append(redis)
        agent = AgentProcess(root / "agent", robot=ROBOT)
        started.append(agent)
        database_url = postgres.create_database("dashboard")
        folders = []
        for name in ("a", "b"):  # A is the primary
            folder = root / name
            shutil.copytree(RELAY, folder / "packages" / "relay")
            (folder / "settings.toml").write_text(
                settings_toml(database_url, redis, agent, primary=name == "a"))
            folders.append(folder)
        # both start at once, on an empty database: its schema must be created once
        with ThreadPoolExecutor(2) as pool:
            futures = [pool.submit(LiveServer, folder) for folder in folders]
            servers = []
            for future in futures:
                try:
                    servers.append(future.result())
                except Exception:
                    for other in futures:
                        if other.done() and other.exception() is None:
                            other.result().stop()
                    raise
        a, b = servers
        started += [a, b]
        port = free_port()
        nginx = Nginx(root / "nginx", UPSTREAM.format(a=a.port, b=b.port, port=port, cookie=NODE_COOKIE))
        started.append(nginx)
        nginx.wait(port)
        c = Cluster(root, postgres, redis, agent, a, b, nginx, f"http://127.0.0.1:{port}", database_url)
        for user, role in (("op1", "operator"), ("op2", "operator"), ("watcher", "viewer")):
            added = cli("users", "add", user, "--role", role, data_dir=a.data_dir, input=PASSWORD + "\n")
            assert added.returncode == 0, added.stderr
            made = cli("tokens", "create", "--user", user, data_dir=b.data_dir)  # the other's view of the DB
            assert made.returncode == 0, made.stderr
            c.tokens[role if role == "viewer" else user] = made.stdout.strip().splitlines()[-1]
        yield c
    finally:
        for client in c.clients if c is not None else []:
            try:
                client.disconnect()
            except Exception:
                pass
        for thing in reversed(started):
            thing.stop()


