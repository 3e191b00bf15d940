"""The gunicorn worker's memory: at most two glibc malloc arenas however many request threads it
runs (dashboard/server.py, limit_malloc_arenas). With glibc's default (one arena per thread up to
8 per core) the long soak's RSS kept growing: free memory held in arenas other threads never
allocate from (bench/RESULTS.md, "Soak")."""

from __future__ import annotations

import socket
import time
from pathlib import Path

import psutil
from helpers import wait_for

from dashboard.server import MALLOC_ARENAS

THREADS = 24  # request threads held at once: more than 8 per core on the test machines
HEAP_SIZE = 64 << 20  # glibc's HEAP_MAX_SIZE on 64-bit: each extra arena is one such mapping


def extra_arenas(pid: int) -> int:
    """The process's glibc arenas besides the main one (which lives on the brk heap): each is an
    anonymous mapping of 64 MiB aligned on 64 MiB, read-write as far as it is used, the rest
    reserved (---p). Linux /proc/PID/maps, as `pmap` shows it."""
    regions = []
    for line in Path(f"/proc/{pid}/maps").read_text().splitlines():
        fields = line.split()
        if len(fields) == 5:  # anonymous: no path
            start, end = (int(x, 16) for x in fields[0].split("-"))
            regions.append((start, end, fields[1]))
    count = 0
    for i, (start, end, perms) in enumerate(regions):
        if start % HEAP_SIZE or not perms.startswith("rw"):
            continue
        reserved_end = end
        if i + 1 < len(regions) and regions[i + 1][0] == end and regions[i + 1][2] == "---p":
            reserved_end = regions[i + 1][1]
        count += reserved_end - start == HEAP_SIZE
    return count


def busy_threads(server, n: int) -> list[socket.socket]:
    """``n`` requests whose body is still coming: each holds a worker thread, which has read
    (and allocated for) its head and the first part of its body. (A head still coming holds no
    thread: dashboard/gunicorn_worker.py.)"""
    host, port = server.url[7:].split(":")
    socks = []
    for _ in range(n):
        s = socket.create_connection((host, int(port)), timeout=10)
        s.sendall(b"POST /login HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/x-www-form-urlencoded\r\n"
                  b"Content-Length: 6000\r\nX-Part: " + b"a" * 3000 + b"\r\n\r\nusername=" + b"b" * 2000)
        socks.append(s)
    return socks


def worker_of(server) -> psutil.Process:
    children = psutil.Process(server.proc.pid).children()
    assert len(children) == 1
    return children[0]


def arenas_with_busy_threads(server) -> int:
    worker = worker_of(server)
    socks = busy_threads(server, THREADS)
    try:
        assert wait_for(lambda: worker.num_threads() > THREADS, timeout=30), worker.num_threads()
        time.sleep(0.5)  # every thread has read its bytes
        arenas = extra_arenas(worker.pid)
        for s in socks:  # the bodies end: each is answered and the thread is free again
            s.sendall(b"c" * (6000 - len(b"username=") - 2000))
            assert s.recv(12).startswith(b"HTTP/1.1 ")
        return arenas
    finally:
        for s in socks:
            s.close()


def test_the_worker_uses_at_most_two_malloc_arenas_with_many_threads(live_server):
    limited = arenas_with_busy_threads(live_server())
    assert limited <= MALLOC_ARENAS - 1, limited
    # an operator's MALLOC_ARENA_MAX is left alone, and the count above is not blind: with 8
    # (glibc's default is 8 per core) the busy threads spread over more arenas
    chosen = arenas_with_busy_threads(live_server(env={"MALLOC_ARENA_MAX": "8"}))
    assert MALLOC_ARENAS <= chosen <= 8 - 1, chosen
