"""Robot links across a network: TLS with a pinned certificate or a lab CA, and a token per
robot. Real agents on 127.0.0.1 with certificates made in the test."""

import time

import pytest
from certificates import make_certificate
from helpers import wait_for
from servers import AgentProcess, free_port

from robot_link.tls import certificate_fingerprint


@pytest.fixture
def tls_agent(tmp_path):
    """A real agent serving TLS on 127.0.0.1 with a certificate signed by a lab CA."""
    ca_cert, ca_key, ca_file, _ = make_certificate(tmp_path, "lab-ca", ca=True)
    _, _, cert_file, key_file = make_certificate(tmp_path, "robot", issuer=(ca_cert, ca_key))
    port = free_port()
    proc = AgentProcess(tmp_path / "agent", "--listen", f"tcp:127.0.0.1:{port}", "--tls-cert", str(cert_file),
                        "--tls-key", str(key_file))
    proc.tls_address, proc.cert_file, proc.ca_file = f"tls:127.0.0.1:{port}", cert_file, ca_file
    yield proc
    proc.stop()


@pytest.fixture
def linked(make_app, accounts_for):
    """The dashboard app for some robot configuration, its robots started (stopped after)."""
    started = []

    def _make(**config):
        app = make_app(**config)
        st = app.extensions["robot_dashboard"]
        st.robots.start()
        started.append(st.robots)
        app.tokens = accounts_for(app)
        return app, st.robots.links[0]

    yield _make
    for robots in started:
        robots.stop()


def listed_status(app) -> dict:
    """The robot as the dashboard shows it (GET /api/robots, what the robots bar reads)."""
    response = app.test_client().get("/api/robots", headers={"Authorization": f"Bearer {app.tokens['viewer']}"})
    assert response.status_code == 200
    return response.json[0]


def test_agent_prints_the_fingerprint_to_pin(tls_agent):
    fingerprint = certificate_fingerprint(tls_agent.cert_file)
    assert any(f"TLS certificate {fingerprint}" in line for line in tls_agent.lines)


def test_a_pinned_robot_connects_and_drives(tls_agent, linked):
    fingerprint = certificate_fingerprint(tls_agent.cert_file).upper().replace("SHA256:", "")  # openssl's style
    app, link = linked(robots=[tls_agent.tls_address],
                       robot_links={tls_agent.tls_address: {"fingerprint": fingerprint,
                                                            "token_file": str(tls_agent.token_file)}})
    assert link.wait_online(10), link.last_error
    seq = link.drive(0.3, 0.0)
    ack = link.wait_ack(seq, 2)
    assert ack is not None and ack.held is None and ack.v > 0
    assert wait_for(lambda: link.wanted("telemetry") is not None)
    assert listed_status(app)["status"] == "online"


def test_a_robot_with_another_certificate_is_refused_and_the_dashboard_says_why(tmp_path, tls_agent, linked):
    _, _, impostor_file, _ = make_certificate(tmp_path, "expected-robot")
    expected = certificate_fingerprint(impostor_file)
    app, link = linked(robots=[tls_agent.tls_address], robot_token_file=str(tls_agent.token_file),
                       robot_links={tls_agent.tls_address: {"fingerprint": expected}})
    assert wait_for(lambda: link.last_error is not None, timeout=5)
    assert not link.online
    shown = listed_status(app)
    assert shown["status"] == "offline"
    assert "does not match the pinned fingerprint" in shown["error"] and expected in shown["error"]
    assert certificate_fingerprint(tls_agent.cert_file) in shown["error"]  # what the robot showed
    # The token was never sent: the agent saw no hello at all (no session, no token refusal).
    assert not [line for line in tls_agent.lines if "wrong token" in line or "connected from" in line]


def test_a_robot_signed_by_the_lab_ca_connects(tls_agent, linked):
    app, link = linked(robots=[tls_agent.tls_address], robot_token_file=str(tls_agent.token_file),
                       robot_tls_ca=str(tls_agent.ca_file))
    assert link.wait_online(10), link.last_error
    assert link.call("describe")["name"] == "testbot"


def test_a_pinned_robot_is_not_held_to_the_lab_ca(tmp_path, tls_agent, linked):
    """The lab CA (robot_tls_ca) is the default for robots without a pin or CA of their own: a
    self-signed, pinned robot beside CA-signed ones connects (docs/configuration.md)."""
    _, _, cert_file, key_file = make_certificate(tmp_path, "solo-robot")  # self-signed
    port = free_port()
    solo = AgentProcess(tmp_path / "solo", "--listen", f"tcp:127.0.0.1:{port}", "--tls-cert", str(cert_file),
                        "--tls-key", str(key_file))
    try:
        address = f"tls:127.0.0.1:{port}"
        app, link = linked(robots=[address], robot_tls_ca=str(tls_agent.ca_file),
                           robot_links={address: {"fingerprint": certificate_fingerprint(cert_file),
                                                  "token_file": str(solo.token_file)}})
        assert link.wait_online(10), link.last_error
    finally:
        solo.stop()


def test_a_robot_signed_by_another_ca_is_refused(tmp_path, tls_agent, linked):
    _, _, other_ca, _ = make_certificate(tmp_path, "other-ca", ca=True)
    app, link = linked(robots=[tls_agent.tls_address], robot_token_file=str(tls_agent.token_file),
                       robot_links={tls_agent.tls_address: {"ca_file": str(other_ca)}})
    assert wait_for(lambda: link.last_error is not None, timeout=5)
    assert not link.online
    error = listed_status(app)["error"]
    assert f"is not trusted by the CA in {other_ca}" in error, error


def test_a_wrong_token_is_refused(tmp_path, tls_agent, linked):
    wrong = tmp_path / "wrong.token"
    wrong.write_text("not-the-robots-token-0123456789\n")
    app, link = linked(robots=[tls_agent.tls_address], robot_token_file=str(tls_agent.token_file),
                       robot_links={tls_agent.tls_address: {"fingerprint": certificate_fingerprint(tls_agent.cert_file),
                                                            "token_file": str(wrong)}})  # the per-robot file wins
    assert wait_for(lambda: link.last_error is not None, timeout=5)
    assert not link.online
    assert "refused by the agent: auth" in listed_status(app)["error"]
    assert wait_for(lambda: any("wrong token" in line for line in tls_agent.lines))


def test_a_refusal_is_reported_once_as_a_change(tmp_path, tls_agent):
    """The dashboard pushes a robot's status when the reason it is offline changes (open pages
    update), not at every reconnect attempt."""
    from dashboard.robots.link import RobotLink
    from dashboard.robots.tls import Trust

    _, _, other, _ = make_certificate(tmp_path, "other")
    changes = []
    link = RobotLink(tls_agent.tls_address, tls_agent.token, trust=Trust(pinned=certificate_fingerprint(other)),
                     on_change=lambda l: changes.append(l.last_error))
    link.start()
    try:
        assert wait_for(lambda: changes, timeout=5)
        time.sleep(2)  # several more attempts (backoff 0.2, 0.5, 1 s), the same reason
        assert len(changes) == 1 and "does not match the pinned fingerprint" in changes[0]
    finally:
        link.stop()
