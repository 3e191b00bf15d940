"""What `make run` starts (scripts/run-dev.sh): the sim agent and a dashboard connected to it;
with ROBOTS=3, a lab of three robots in one world, all linked to the dashboard."""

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


@pytest.fixture(params=[1, 3], ids=["one-robot", "lab-of-3"])
def dev_stack(tmp_path, request):
    port = free_port()
    env = {**os.environ, "BIN": str(Path(sys.executable).parent), "DATA_DIR": str(tmp_path / "data"),
           "PORT": str(port), "ROBOT": "quacky", "ROBOTS": str(request.param)}
    proc = subprocess.Popen([str(ROOT / "scripts" / "run-dev.sh")], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True)
    lines: list[str] = []
    threading.Thread(target=lambda: [lines.append(l) for l in proc.stdout], daemon=True).start()
    url = f"http://127.0.0.1:{port}"
    deadline = time.time() + 30
    while time.time() < deadline and not any("/setup?token=" in l for l in lines):
        assert proc.poll() is None, "".join(lines)
        time.sleep(0.1)
    names = ["quacky"] if request.param == 1 else ["quacky", "quacky2", "quacky3"]
    yield url, lines, names
    os.killpg(proc.pid, signal.SIGTERM)
    proc.wait(timeout=15)
    assert not list((tmp_path / "data").glob("*.sock"))  # the agent was ended with the dashboard


def test_make_run_setup_and_the_simulated_robot_is_online(dev_stack, new_page):
    url, lines, names = dev_stack
    setup = next(re.search(r"(http://\S+/setup\?token=\S+)", l).group(1) for l in lines if "/setup?token=" in l)
    page = new_page().page
    page.goto(setup)
    page.fill('input[name="username"]', "admin")
    page.fill('input[name="password"]', PASSWORD)
    page.fill('input[name="confirm"]', PASSWORD)
    page.click('button[type="submit"]')
    page.wait_for_url(url + "/")
    for name in names:
        robot = page.locator(f'#robot-status [data-robot="{name}"]')
        expect(robot).to_have_attribute("data-state", "online", timeout=10_000)
        expect(robot).to_contain_text(name)
    robots = page.evaluate("fetch('/api/robots').then(r => r.json())")
    assert sorted(r["name"] for r in robots) == names
    for r in robots:
        assert r["status"] == "online" and r["backend"] == "sim"
        assert r["pose"] is not None and r["latency_ms"] is not None
    # a lab's robots stand at their own start poses on the one map
    assert len({(round(r["pose"]["x"], 3), round(r["pose"]["y"], 3)) for r in robots}) == len(names)
