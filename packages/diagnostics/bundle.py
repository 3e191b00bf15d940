"""The support bundle: one zip an admin downloads and attaches to a bug report. Versions,
packages and their state, recent logs, settings and the current checks; secrets redacted."""

from __future__ import annotations

import io
import json
import logging
import platform
import re
import sys
import time
import zipfile
from collections import deque
from importlib import metadata
from typing import Callable

SECRET_KEY = re.compile(r"(secret|token|password|passwd|key|credential|cookie|auth)", re.I)
SECRET_VALUE = re.compile(r"\b(rd[te]_[A-Za-z0-9._~+/=-]{8,})")  # the dashboard's own token formats
REDACTED = "<redacted>"
LOG_LINES = 2000


class RecentLogs(logging.Handler):
    """Keeps the last log lines of this process for the bundle."""

    def __init__(self, capacity: int = LOG_LINES):
        super().__init__(logging.INFO)
        self.lines: deque[str] = deque(maxlen=capacity)
        self.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))

    def emit(self, record: logging.LogRecord) -> None:
        try:
            self.lines.append(self.format(record))
        except Exception:
            pass


def redact(value, hide: Callable[[str, str], str]):
    """Settings-like data with every secret-looking key and every known secret value hidden
    (``hide(text, placeholder)`` replaces the installation's secret values)."""
    if isinstance(value, dict):
        return {k: (REDACTED if SECRET_KEY.search(str(k)) and v not in (None, "", [], {}) else redact(v, hide))
                for k, v in value.items()}
    if isinstance(value, list):
        return [redact(v, hide) for v in value]
    if isinstance(value, str):
        return redact_text(value, hide)
    return value


def redact_text(text: str, hide: Callable[[str, str], str]) -> str:
    return SECRET_VALUE.sub(REDACTED, hide(text, REDACTED))


def versions(packages: list[dict]) -> dict:
    def dist(name):
        try:
            return metadata.version(name)
        except metadata.PackageNotFoundError:
            return None

    return {"python": sys.version, "platform": platform.platform(),
            "dashboard": dist("robot-dashboard"),
            "libraries": {n: dist(n) for n in ("flask", "flask-socketio", "pydantic", "sqlalchemy", "docker",
                                               "opencv-python-headless", "psutil")},
            "packages": packages}


def build(*, settings: dict, packages: list[dict], logs: list[str], checks: list[dict], health: dict,
          events: list[dict], hide: Callable[[str, str], str]) -> bytes:
    buf = io.BytesIO()
    docs = {
        "versions.json": versions(packages),
        "settings.json": redact(settings, hide),
        "checks.json": checks,
        "health.json": redact(health, hide),
        "events.json": events,
    }
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        for name, doc in docs.items():
            zf.writestr(name, redact_text(json.dumps(doc, indent=2, default=str), hide))
        zf.writestr("logs.txt", redact_text("\n".join(logs) + "\n", hide))
        zf.writestr("README.txt", f"robot-dashboard support bundle, made {time.strftime('%Y-%m-%d %H:%M:%S %Z')}.\n"
                                  "Secrets (keys named like secret/token/password/key, and token values) "
                                  f"are replaced by {REDACTED}.\n")
    return buf.getvalue()
