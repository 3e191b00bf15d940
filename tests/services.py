"""Real redis-server, PostgreSQL and nginx from Debian, each on loopback in a temporary folder
of its own, in its own process group, stopped by the harness (tests only)."""

from __future__ import annotations

import os
import pwd
import shutil
import socket
import subprocess
import tempfile
import time
from pathlib import Path

from servers import free_port, stop_group

PG_BIN = Path("/usr/lib/postgresql/15/bin")
REDIS = "redis-server"
NGINX = "/usr/sbin/nginx"


def missing_binaries() -> list[str]:
    wanted = [PG_BIN / "initdb", PG_BIN / "postgres", Path(shutil.which(REDIS) or REDIS), Path(NGINX)]
    return [str(p) for p in wanted if not p.exists()]


def _wait_port(port: int, proc: subprocess.Popen, what: str, log: Path | None = None, timeout: float = 30) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"{what} exited ({proc.returncode}):\n{_tail(log)}")
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.5):
                return
        except OSError:
            time.sleep(0.05)
    stop_group(proc)
    raise RuntimeError(f"{what} did not listen on 127.0.0.1:{port}:\n{_tail(log)}")


def _tail(log: Path | None) -> str:
    return log.read_text(errors="replace")[-3000:] if log is not None and log.exists() else ""


class Redis:
    """``redis-server`` on 127.0.0.1, nothing saved to disk."""

    def __init__(self, folder: Path):
        folder.mkdir(parents=True, exist_ok=True)
        self.port = free_port()
        self.log = folder / "redis.log"
        self.proc = subprocess.Popen(
            [shutil.which(REDIS), "--bind", "127.0.0.1", "--port", str(self.port), "--dir", str(folder),
             "--save", "", "--appendonly", "no", "--daemonize", "no", "--protected-mode", "yes",
             "--logfile", str(self.log)],
            stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT, start_new_session=True)
        _wait_port(self.port, self.proc, "redis-server", self.log)

    def url(self, db: int = 0) -> str:
        return f"redis://127.0.0.1:{self.port}/{db}"

    def stop(self) -> None:
        stop_group(self.proc)


class Postgres:
    """A throwaway PostgreSQL cluster: initdb in a temporary folder, the server on 127.0.0.1
    with its Unix socket in that folder, trust authentication for its one role (loopback only).
    PostgreSQL refuses to run as root: as root (CI) it runs as ``nobody``."""

    ROLE = "dashboard"

    def __init__(self):
        # not under pytest's tmp_path: its folders are 0700 root, which ``nobody`` cannot enter
        self.folder = Path(tempfile.mkdtemp(prefix="rd-postgres-"))
        self.data = self.folder / "data"
        self.log = self.folder / "postgres.log"
        self.port = free_port()
        prefix: list[str] = []
        if os.geteuid() == 0:
            nobody = pwd.getpwnam("nobody")
            os.chown(self.folder, nobody.pw_uid, nobody.pw_gid)
            prefix = ["runuser", "-u", "nobody", "--"]
        self._as = prefix
        subprocess.run([*prefix, str(PG_BIN / "initdb"), "-D", str(self.data), "-U", self.ROLE, "--auth=trust",
                        "--encoding=UTF8", "--no-sync"], check=True, capture_output=True, timeout=120)
        self.proc = subprocess.Popen(
            [*prefix, str(PG_BIN / "postgres"), "-D", str(self.data), "-h", "127.0.0.1", "-p", str(self.port),
             "-k", str(self.folder), "-c", "fsync=off", "-c", "max_connections=200",
             "-c", f"log_directory={self.folder}", "-c", "logging_collector=off"],
            stdout=open(self.log, "wb"), stderr=subprocess.STDOUT, start_new_session=True)
        _wait_port(self.port, self.proc, "postgres", self.log)
        self._wait_accepting()

    def _wait_accepting(self, timeout: float = 30) -> None:
        import psycopg

        deadline = time.monotonic() + timeout
        while True:
            try:
                psycopg.connect(self.dsn("postgres"), connect_timeout=2).close()
                return
            except psycopg.OperationalError:  # "the database system is starting up"
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.1)

    def dsn(self, database: str) -> str:
        return f"host=127.0.0.1 port={self.port} user={self.ROLE} dbname={database}"

    def create_database(self, name: str) -> str:
        """A new, empty database; its SQLAlchemy URL."""
        import psycopg

        with psycopg.connect(self.dsn("postgres"), autocommit=True) as conn:
            conn.execute(f'CREATE DATABASE "{name}"')
        return f"postgresql+psycopg://{self.ROLE}@127.0.0.1:{self.port}/{name}"

    def new_database(self) -> str:
        """A new, empty database of a name not used before on this server; its SQLAlchemy URL."""
        self._made = getattr(self, "_made", 0) + 1
        return self.create_database(f"t{self._made}")

    def stop(self) -> None:
        stop_group(self.proc)  # SIGTERM: PostgreSQL's smart shutdown, then SIGKILL after 10 s
        shutil.rmtree(self.folder, ignore_errors=True)


NGINX_CONF = """\
daemon off;
master_process on;
worker_processes 1;
pid {prefix}/nginx.pid;
error_log {prefix}/error.log warn;
events {{ worker_connections 1024; }}
http {{
    access_log {prefix}/access.log;
    client_body_temp_path {prefix}/client_body;
    proxy_temp_path {prefix}/proxy;
    fastcgi_temp_path {prefix}/fastcgi;
    uwsgi_temp_path {prefix}/uwsgi;
    scgi_temp_path {prefix}/scgi;
{body}
}}
"""


class Nginx:
    """Debian's nginx with its own configuration and prefix folder, in the foreground."""

    def __init__(self, folder: Path, http_body: str):
        folder.mkdir(parents=True, exist_ok=True)
        self.folder = folder
        self.conf = folder / "nginx.conf"
        self.conf.write_text(NGINX_CONF.format(prefix=folder, body=http_body))
        self.log = folder / "error.log"
        cmd = [NGINX, "-p", str(folder), "-c", str(self.conf), "-e", str(self.log)]
        check = subprocess.run([*cmd, "-t"], capture_output=True, text=True, timeout=30)
        if check.returncode != 0:
            raise RuntimeError(f"nginx -t failed:\n{check.stderr}")
        self.proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT, start_new_session=True)

    def wait(self, port: int) -> None:
        _wait_port(port, self.proc, "nginx", self.log)

    def stop(self) -> None:
        stop_group(self.proc)
