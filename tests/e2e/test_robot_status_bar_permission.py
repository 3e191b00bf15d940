"""The shell's robot status bar shows the robot list's data, so it follows the robot list's
permission (`core.view`, as `GET /api/robots`): in real Chromium a viewer sees the robot and its
state change, a role without `core.view` sees no bar and no robot name on its pages; over HTTP
the robot list is 403 for that role and its pages name no robot; over Socket.IO its shell gets
no `robots` push while a viewer's shell, told of the same change, does."""

from __future__ import annotations

import time

import pytest
import requests
import socketio
from helpers import PASSWORD, cli, wait_for
from playwright.sync_api import expect

from ui import add_user, ui_login

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(240)]
ROBOT = "testbot"  # the agent fixture's robot


def _token(server, user: str) -> str:
    made = cli("tokens", "create", "--user", user, data_dir=server.data_dir)
    assert made.returncode == 0, made.stderr
    return made.stdout.strip().splitlines()[-1]


def _role_without_core_view(server) -> None:
    """A role of the admin's making that may watch cameras and nothing else: no `core.view`."""
    add_user(server, "boss", "admin")
    headers = {"Authorization": f"Bearer {_token(server, 'boss')}"}
    made = requests.post(f"{server.url}/api/core/roles", json={"name": "watcher"}, headers=headers, timeout=10)
    assert made.status_code == 201, made.text
    put = requests.put(f"{server.url}/api/core/roles/watcher/permissions", json={"permissions": ["camera.view"]},
                       headers=headers, timeout=10)
    assert put.status_code == 200, put.text


def _shell(server, token: str) -> tuple[socketio.Client, list[list[dict]]]:
    pushed: list[list[dict]] = []
    client = socketio.Client(reconnection=False)
    client.on("robots", lambda robots: pushed.append(robots))
    client.connect(server.url, namespaces=["/"], transports=["websocket"], auth={"token": token}, wait_timeout=10)
    return client, pushed


def test_the_status_bar_follows_the_robot_lists_permission(live_server, agent, new_page):
    server = live_server("--robot", agent.address, "--robot-token-file", str(agent.token_file))
    _role_without_core_view(server)
    add_user(server, "val", "viewer")
    add_user(server, "wes", "watcher")

    # what the person sees: the viewer has the bar with the robot; the watcher has no bar at all
    val, wes = new_page().page, new_page().page
    ui_login(val, server, "val")
    ui_login(wes, server, "wes")
    expect(val.locator(f'#robot-status .robot[data-robot="{ROBOT}"]')).to_have_attribute("data-state", "online",
                                                                                         timeout=20_000)
    expect(wes.locator("#robot-status")).to_have_count(0)
    assert ROBOT not in wes.content()
    wes.click('nav a[data-pkg="camera"]')  # the one page the watcher may open (its cameras): no bar there
    expect(wes.locator(f'[data-camera="{ROBOT}/front"]').first).to_be_visible(timeout=20_000)
    expect(wes.locator("#robot-status")).to_have_count(0)

    # HTTP: the robot list is refused, the pages name no robot
    wes_token, val_token = _token(server, "wes"), _token(server, "val")
    assert requests.get(server.url + "/api/robots", headers={"Authorization": f"Bearer {wes_token}"},
                        timeout=10).status_code == 403
    assert ROBOT in requests.get(server.url + "/", headers={"Authorization": f"Bearer {val_token}"}, timeout=10).text
    assert ROBOT not in requests.get(server.url + "/", headers={"Authorization": f"Bearer {wes_token}"}, timeout=10).text

    # Socket.IO: the robot goes offline and comes back; the viewer's shells are told, the watcher's not
    val_shell, to_val = _shell(server, val_token)
    wes_shell, to_wes = _shell(server, wes_token)
    try:
        agent.stop()
        expect(val.locator(f'#robot-status .robot[data-robot="{ROBOT}"]')).to_have_attribute("data-state", "offline",
                                                                                             timeout=30_000)
        agent.start()
        assert wait_for(lambda: any(r["name"] == ROBOT and r["status"] == "online" for p in to_val for r in p), 30, 0.2), to_val
        assert any(r["status"] != "online" for p in to_val for r in p), to_val
        time.sleep(2)  # the same emits reached the watcher's shell by now, had they been sent to it
        assert to_wes == [], to_wes
        expect(wes.locator("#robot-status")).to_have_count(0)
    finally:
        val_shell.disconnect()
        wes_shell.disconnect()
