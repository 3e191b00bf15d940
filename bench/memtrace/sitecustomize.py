"""Memory diagnostics inside `dashboard serve`'s gunicorn worker, for bench/soak.py --memtrace.

Loaded by Python at start-up when this folder is on PYTHONPATH (as ``sitecustomize``), it does
nothing unless MEMTRACE_DIR is set and the process is ``dashboard serve``; then, in the worker
(forked by gunicorn's master), it starts a thread that every MEMTRACE_EVERY
seconds appends one JSON line to MEMTRACE_DIR/worker.jsonl: RSS and anonymous memory
(smaps_rollup), threads, glibc's malloc totals (mallinfo2: bytes in use, free inside the heap)
and its number of arenas (malloc_info), SQLite's own allocations (sqlite3_memory_used), and
what tracemalloc traces (started MEMTRACE_DELAY s in, once the app is built). Every
MEMTRACE_SNAPSHOT_EVERY seconds after that it also dumps a tracemalloc
snapshot (snap-<seconds>.tracemalloc), which soak.py diffs. Bench-only: never in the product."""

from __future__ import annotations

import os
import sys


def _is_dashboard_serve() -> bool:
    return os.path.basename(sys.argv[0] or "") == "dashboard" and "serve" in sys.argv[1:2]


def _libc():
    import ctypes

    libc = ctypes.CDLL("libc.so.6")

    class MallInfo2(ctypes.Structure):
        _fields_ = [(name, ctypes.c_size_t) for name in
                    ("arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks", "fsmblks", "uordblks", "fordblks",
                     "keepcost")]

    libc.mallinfo2.restype = MallInfo2
    libc.open_memstream.restype = ctypes.c_void_p
    libc.open_memstream.argtypes = [ctypes.POINTER(ctypes.c_char_p), ctypes.POINTER(ctypes.c_size_t)]
    libc.malloc_info.argtypes = [ctypes.c_int, ctypes.c_void_p]
    libc.fclose.argtypes = [ctypes.c_void_p]
    libc.free.argtypes = [ctypes.c_void_p]
    return libc


def _malloc_info_xml(libc) -> str:
    import ctypes

    buf, size = ctypes.c_char_p(), ctypes.c_size_t()
    stream = libc.open_memstream(ctypes.byref(buf), ctypes.byref(size))
    libc.malloc_info(0, stream)
    libc.fclose(stream)
    text = ctypes.string_at(buf, size.value).decode()
    libc.free(ctypes.cast(buf, ctypes.c_void_p))
    return text


def _sqlite_memory_used():
    import ctypes

    try:
        lib = ctypes.CDLL("libsqlite3.so.0")  # the one _sqlite3 is linked with: dlopen returns it
        lib.sqlite3_memory_used.restype = ctypes.c_int64
        return lib.sqlite3_memory_used()
    except OSError:
        return None


def _sample(libc, t0: float) -> dict:
    import re
    import time
    import tracemalloc

    rollup = {}
    with open("/proc/self/smaps_rollup") as f:
        for line in list(f)[1:]:
            key, _, rest = line.partition(":")
            rollup[key] = int(rest.split()[0])
    threads = len(os.listdir("/proc/self/task"))
    info = libc.mallinfo2()
    xml = _malloc_info_xml(libc)
    heaps = re.findall(r'<heap nr="\d+">.*?<system type="current" size="(\d+)"/>', xml, re.S)
    traced, _ = tracemalloc.get_traced_memory()
    mib = 1 / 2**20
    return {"t_s": round(time.time() - t0, 1), "rss_mib": round(rollup["Rss"] / 1024, 1),
            "anon_mib": round(rollup["Anonymous"] / 1024, 1), "threads": threads,
            "malloc_in_use_mib": round((info.uordblks + info.hblkhd) * mib, 1),
            "malloc_free_in_heap_mib": round(info.fordblks * mib, 1),
            "malloc_arenas": len(heaps), "malloc_arena_sizes_mib": [round(int(s) * mib, 1) for s in heaps],
            "sqlite_mib": None if (s := _sqlite_memory_used()) is None else round(s * mib, 2),
            "tracemalloc_traced_mib": round(traced * mib, 1),
            "tracemalloc_own_mib": round(tracemalloc.get_tracemalloc_memory() * mib, 1)}


def _run(folder: str, every: float, snapshot_every: float) -> None:
    import json
    import threading
    import time
    import tracemalloc

    libc = _libc()
    t0 = time.time()
    # tracing starts once the app is built (tracing its imports would slow the start past what
    # the bench waits for); the growth after the warm-up is what is looked for
    delay = float(os.environ.get("MEMTRACE_DELAY", "30"))

    def loop():
        next_snapshot = delay
        while True:
            try:
                if not tracemalloc.is_tracing() and time.time() - t0 >= delay:
                    tracemalloc.start(int(os.environ.get("MEMTRACE_FRAMES", "12")))
                line = _sample(libc, t0)
                with open(os.path.join(folder, "worker.jsonl"), "a") as f:
                    f.write(json.dumps(line) + "\n")
                if tracemalloc.is_tracing() and line["t_s"] >= next_snapshot:
                    next_snapshot += snapshot_every
                    tracemalloc.take_snapshot().dump(os.path.join(folder, f"snap-{int(line['t_s']):05d}.tracemalloc"))
                    with open(os.path.join(folder, f"malloc-{int(line['t_s']):05d}.xml"), "w") as f:
                        f.write(_malloc_info_xml(libc))
            except Exception as exc:  # noqa: BLE001  (a diagnostic never takes the worker down)
                print(f"memtrace: {exc!r}", file=sys.stderr, flush=True)
            time.sleep(every)

    threading.Thread(target=loop, name="memtrace", daemon=True).start()


def _install() -> None:
    folder = os.environ.get("MEMTRACE_DIR")
    if not folder or not _is_dashboard_serve():
        return
    every = float(os.environ.get("MEMTRACE_EVERY", "10"))
    snapshot_every = float(os.environ.get("MEMTRACE_SNAPSHOT_EVERY", "60"))
    started = []

    def in_child():  # in gunicorn's worker only (the master forks it; the app lives there), once
        if not started:
            started.append(True)
            _run(folder, every, snapshot_every)

    os.register_at_fork(after_in_child=in_child)


_install()
