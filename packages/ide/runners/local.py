"""Local processes: each in its own session and process group (so children die with it),
output to a log file, recorded in a state file to find orphans after a dashboard restart.
Each is started by ``dashboard.api.start_child``: it dies with the dashboard, even when that is
killed with SIGKILL, and not with the thread that launched it."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import threading
import time
from pathlib import Path

import psutil

from dashboard.api import start_child

STOP_GRACE_S = 5.0


class LocalRunner:
    name = "local"

    def __init__(self, state_file: Path, log):
        self.state_file = state_file
        self.log = log
        self._lock = threading.Lock()

    # -- the record of what runs, for orphan cleanup ------------------------------------------
    def _read(self) -> dict:
        try:
            return json.loads(self.state_file.read_text())
        except (OSError, ValueError):
            return {}

    def _write(self, records: dict) -> None:
        tmp = self.state_file.with_suffix(".tmp")
        tmp.write_text(json.dumps(records))
        os.replace(tmp, self.state_file)

    def _record(self, instance, pid: int) -> None:
        with self._lock:
            records = self._read()
            entry = records.setdefault(instance.id, {"service": instance.service, "owner": instance.owner, "groups": []})
            entry["groups"].append([pid, psutil.Process(pid).create_time()])
            self._write(records)

    def _forget(self, instance_id: str) -> None:
        with self._lock:
            records = self._read()
            if records.pop(instance_id, None) is not None:
                self._write(records)

    # -- Runner -------------------------------------------------------------------------------
    def launch(self, instance, index: int, argv: list[str], env: dict[str, str]) -> None:
        log_path = instance.instance_dir / "service.log"
        with open(log_path, "ab") as out:
            out.write(f"--- {time.strftime('%H:%M:%S')} starting: {' '.join(argv)}\n".encode())
            out.flush()
            proc = start_child(argv, stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT,
                               cwd=instance.workspace, env={**os.environ, **env}, start_new_session=True)
        instance.handle = (instance.handle or []) + [proc]
        self._record(instance, proc.pid)

    def alive(self, instance) -> bool:
        procs = instance.handle or []
        return bool(procs) and all(p.poll() is None for p in procs)

    def stop(self, instance) -> None:
        procs = list(reversed(instance.handle or []))
        for proc in procs:
            _signal_group(proc.pid, signal.SIGTERM)
        deadline = time.monotonic() + STOP_GRACE_S
        for proc in procs:
            try:
                proc.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass
            _signal_group(proc.pid, signal.SIGKILL)  # also children that outlived their parent
            try:
                proc.wait(1.0)
            except subprocess.TimeoutExpired:
                self.log.error("process %s of %s did not end after SIGKILL", proc.pid, instance.id)
        self._forget(instance.id)

    def logs(self, instance, tail: int) -> str:
        try:
            lines = (instance.instance_dir / "service.log").read_text(errors="replace").splitlines()
        except OSError:
            return ""
        return "\n".join(lines[-tail:])

    def cleanup_orphans(self) -> list[str]:
        cleaned = []
        with self._lock:
            records = self._read()
            for instance_id, entry in records.items():
                for pid, created in entry.get("groups", []):
                    try:
                        same = abs(psutil.Process(pid).create_time() - created) < 0.01
                    except psutil.Error:
                        same = False
                    group_left = _group_exists(pid)
                    if same or group_left:
                        _signal_group(pid, signal.SIGTERM)
                        _wait_group(pid, STOP_GRACE_S)
                        _signal_group(pid, signal.SIGKILL)
                        cleaned.append(f"{entry.get('service')} ({instance_id}) process group {pid}")
            self._write({})
        return cleaned


def _signal_group(pgid: int, sig: int) -> None:
    try:
        os.killpg(pgid, sig)
    except (ProcessLookupError, PermissionError):
        pass


def _group_exists(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
        return True
    except (ProcessLookupError, PermissionError):
        return False


def _wait_group(pgid: int, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while _group_exists(pgid) and time.monotonic() < deadline:
        time.sleep(0.05)
