"""Helpers shared by the tests (constants, login, the real CLI)."""

from __future__ import annotations

import re
import subprocess
import sys
import time
from pathlib import Path

ROLES = ["viewer", "operator", "developer", "admin"]
PASSWORD = "correct horse battery"
ROOT = Path(__file__).resolve().parent.parent
HELLO = ROOT / "docs" / "examples" / "hello"
BROKEN = Path(__file__).resolve().parent / "data" / "broken"


def csrf_from(html: str) -> str:
    m = re.search(r'name="csrf-token" content="([^"]+)"', html) or re.search(
        r'name="csrf_token" value="([^"]+)"', html)
    assert m, "no CSRF token in page"
    return m.group(1)


def login(client, name: str, password: str = PASSWORD):
    page = client.get("/login")
    return client.post("/login", data={"username": name, "password": password,
                                       "csrf_token": csrf_from(page.get_data(as_text=True))})


def cli(*args: str, data_dir, input: str | None = None):
    """Run the real ``dashboard`` console script."""
    return subprocess.run([str(Path(sys.executable).parent / "dashboard"), *args, "--data-dir", str(data_dir)],
                          input=input, capture_output=True, text=True, timeout=60)


def wait_for(predicate, timeout: float = 5.0, step: float = 0.02) -> bool:
    """Poll ``predicate`` until it is true or ``timeout`` seconds pass."""
    deadline = time.time() + timeout
    while time.time() < deadline:
        if predicate():
            return True
        time.sleep(step)
    return False
