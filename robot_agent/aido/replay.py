"""Replay an episode log: send the recorded robot-side messages to an agent again (through the
same FIFOs) and compare its commands with the recorded ones. A deterministic agent must answer
the same; anything else shows that the log or the agent changed."""

from __future__ import annotations

import os
import time
from pathlib import Path

from .endpoint import _drain_until_closed, read_log
from .wire import control, read_item, write_item

ROBOT_TOPICS = ("episode_start", "observations", "get_commands")


def replay(log_path: Path, folder: Path, robot: str, timeout: float = 30.0) -> dict:
    envelopes = read_log(log_path)
    recorded = [e["data"] for e in envelopes if e.get("topic") == "commands"]
    path_in, path_out = Path(folder) / f"{robot}-in", Path(folder) / f"{robot}-out"
    if not path_in.exists():
        os.mkfifo(path_in, 0o600)
    out_fh = open(path_in, "wb", buffering=0)  # blocks until the agent opens it
    deadline = time.monotonic() + timeout
    while not path_out.exists():
        if time.monotonic() > deadline:
            raise TimeoutError("the agent did not create its output FIFO")
        time.sleep(0.05)
    in_fd = os.open(path_out, os.O_RDONLY)
    replayed = []
    try:
        write_item(out_fh, control("capabilities", {"z2": {"protocol-reflection": False}}))
        _until_over(in_fd, timeout)
        write_item(out_fh, {"compat": ["z2"], "topic": "seed", "data": 0, "timing": {}})
        _until_over(in_fd, timeout)
        for env in envelopes:
            if env.get("topic") in ROBOT_TOPICS:
                write_item(out_fh, env)
                replayed += [m["data"] for m in _until_over(in_fd, timeout) if m.get("topic") == "commands"]
    finally:
        out_fh.close()
        _drain_until_closed(in_fd, 5.0)
        os.close(in_fd)
    return {"recorded": recorded, "replayed": replayed, "same": recorded == replayed}


def _until_over(fd: int, timeout: float) -> list[dict]:
    topics = []
    while True:
        item = read_item(fd, timeout)
        if isinstance(item, dict) and item.get("control") == "over":
            return topics
        if isinstance(item, dict) and item.get("control") == "aborted":
            raise RuntimeError(f"the agent aborted: {item.get('data')}")
        if isinstance(item, dict) and "topic" in item:
            topics.append(item)
