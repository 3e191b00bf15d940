"""A person sees why a robot across the network is refused: its certificate is not the pinned one."""

from certificates import make_certificate
from helpers import wait_for
from playwright.sync_api import expect
from servers import AgentProcess, free_port
from ui import add_user, ui_login

from robot_link.tls import certificate_fingerprint


def test_the_robots_bar_says_the_certificate_does_not_match(tmp_path, live_server, new_page):
    _, _, cert, key = make_certificate(tmp_path, "robot")
    _, _, expected, _ = make_certificate(tmp_path, "expected")
    port = free_port()
    agent = AgentProcess(tmp_path / "agent", "--listen", f"tcp:127.0.0.1:{port}", "--tls-cert", str(cert),
                         "--tls-key", str(key))
    try:
        address = f"tls:127.0.0.1:{port}"
        server = live_server(settings=f'robots = ["{address}"]\nrobot_token_file = "{agent.token_file}"\n'
                                      f'[robot_links."{address}"]\nfingerprint = "{certificate_fingerprint(expected)}"\n')
        assert wait_for(lambda: any("does not match the pinned fingerprint" in l for l in server.lines), timeout=10)
        add_user(server, "val", "viewer")
        w = new_page()
        ui_login(w.page, server, "val")
        robot = w.page.locator(f'#robot-status .status.robot[data-robot="{address}"]')
        expect(robot.locator(".status-text")).to_have_text("offline")
        title = robot.get_attribute("title")
        assert "does not match the pinned fingerprint" in title and certificate_fingerprint(cert) in title, title
        assert w.errors == []
    finally:
        agent.stop()
