"""Robot link settings: a TLS robot must say whom it trusts, fingerprints are checked, and
every robot has a token; a mistake stops the start with a message naming the robot."""

import pytest

from dashboard.config import ConfigError, load_config
from robot_link.addresses import parse_connect

PIN = "sha256:" + "ab" * 32


def test_addresses():
    assert parse_connect("tls:robot.lab:7000") == ("tcp", ("robot.lab", 7000), True)
    assert parse_connect("tcp:127.0.0.1:7000") == ("tcp", ("127.0.0.1", 7000), False)
    assert parse_connect("unix:/run/a.sock") == ("unix", "/run/a.sock", False)
    for bad in ("tls:robot.lab", "udp:a:1", "tls:a:99999"):
        with pytest.raises(ValueError, match="unix:PATH, tcp:HOST:PORT or tls:HOST:PORT"):
            parse_connect(bad)


def test_a_tls_robot_without_trust_is_refused(tmp_path):
    with pytest.raises(ConfigError, match=r'tls:r1:7000 uses TLS but nothing says which certificate to trust'):
        load_config(tmp_path, robots=["tls:r1:7000"], robot_token_file=tmp_path / "t")


def test_a_robot_without_a_token_is_refused(tmp_path):
    with pytest.raises(ConfigError, match=r"tls:r1:7000 has no link token"):
        load_config(tmp_path, robots=["tls:r1:7000"], robot_links={"tls:r1:7000": {"fingerprint": PIN}})


def test_fingerprints_are_checked_and_written_one_way(tmp_path):
    with pytest.raises(ConfigError, match=r"robot_links.tls:r1:7000.fingerprint.*64 hex digits"):
        load_config(tmp_path, robot_links={"tls:r1:7000": {"fingerprint": "sha256:abc"}})
    openssl_style = ":".join(["AB"] * 32)
    config = load_config(tmp_path, robots=["tls:r1:7000"], robot_links={
        "tls:r1:7000": {"fingerprint": openssl_style, "token_file": str(tmp_path / "r1.token")}})
    assert config.robot_links["tls:r1:7000"].fingerprint == PIN


def test_settings_file_per_robot_tables(tmp_path):
    (tmp_path / "settings.toml").write_text(
        'robots = ["tls:r1:7000", "unix:/run/r2.sock"]\n'
        f'robot_token_file = "{tmp_path}/lab.token"\n'
        f'[robot_links."tls:r1:7000"]\nfingerprint = "{PIN}"\ntoken_file = "{tmp_path}/r1.token"\n')
    config = load_config(tmp_path)
    assert config.robot_links["tls:r1:7000"].token_file == tmp_path / "r1.token"
    with pytest.raises(ConfigError, match="robot_links.tls:r1:7000.fringerprint"):
        load_config(tmp_path, robot_links={"tls:r1:7000": {"fringerprint": PIN}})


def test_support_bundles_hide_every_robot_token(tmp_path, make_app):
    from dashboard.api import support_snapshot

    lab, own = tmp_path / "lab.token", tmp_path / "r1.token"
    lab.write_text("lab-token-0123456789abcdef\n")
    own.write_text("robot-one-token-0123456789\n")
    app = make_app(robots=["unix:/nonexistent/r2.sock", "tls:127.0.0.1:9"], robot_token_file=str(lab),
                   robot_links={"tls:127.0.0.1:9": {"fingerprint": PIN, "token_file": str(own)}})
    with app.app_context():
        redact = support_snapshot()["redact"]
        assert redact("log: lab-token-0123456789abcdef robot-one-token-0123456789") == "log: <redacted> <redacted>"
