"""What `make run` starts (scripts/run-dev.sh): the sim agent and a dashboard connected to it."""

import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from helpers import PASSWORD, ROOT
from playwright.sync_api import expect
from servers import free_port

pytestmark = pytest.mark.e2e


@pytest.fixture
def dev_stack(tmp_path):
    port = free_port()
    env = {**os.environ, "BIN": str(Path(sys.executable).parent), "DATA_DIR": str(tmp_path / "data"),
           "PORT": str(port), "ROBOT": "quacky"}
    proc = subprocess.Popen([str(ROOT / "scripts" / "run-dev.sh")], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True)
    lines: list[str] = []
    threading.Thread(target=lambda: [lines.append(l) for l in proc.stdout], daemon=True).start()
    url = f"http://127.0.0.1:{port}"
    deadline = time.time() + 30
    while time.time() < deadline and not any("/setup?token=" in l for l in lines):
        assert proc.poll() is None, "".join(lines)
        time.sleep(0.1)
    yield url, lines, tmp_path / "data"
    os.killpg(proc.pid, signal.SIGTERM)
    proc.wait(timeout=15)
    assert not (tmp_path / "data" / "agent.sock").exists()  # the agent was ended with the dashboard


def test_make_run_setup_and_the_simulated_robot_is_online(dev_stack, new_page):
    url, lines, data_dir = dev_stack
    setup = next(re.search(r"(http://\S+/setup\?token=\S+)", l).group(1) for l in lines if "/setup?token=" in l)
    page = new_page().page
    page.goto(setup)
    page.fill('input[name="username"]', "admin")
    page.fill('input[name="password"]', PASSWORD)
    page.fill('input[name="confirm"]', PASSWORD)
    page.click('button[type="submit"]')
    page.wait_for_url(url + "/")
    robot = page.locator('#robot-status [data-robot="quacky"]')
    expect(robot).to_have_attribute("data-state", "online", timeout=10_000)
    expect(robot).to_contain_text("quacky")
    robots = page.evaluate("fetch('/api/robots').then(r => r.json())")
    assert robots[0]["name"] == "quacky" and robots[0]["status"] == "online" and robots[0]["backend"] == "sim"
    assert robots[0]["pose"] is not None and robots[0]["latency_ms"] is not None
