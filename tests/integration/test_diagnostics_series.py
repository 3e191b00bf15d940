"""The diagnostics history names its series after what a person knows (robots by name), never
after a socket address: a real dashboard linked to a robot whose agent starts only later."""

import requests
from helpers import PASSWORD, cli, wait_for
from servers import AgentProcess, LiveServer, free_port


def test_a_robot_that_has_not_answered_yet_gets_no_series_named_after_its_address(tmp_path):
    port = free_port()
    address = f"tcp:127.0.0.1:{port}"
    token_file = tmp_path / "robot.token"
    token_file.write_text("t" * 32 + "\n")
    token_file.chmod(0o600)
    server = LiveServer(tmp_path / "data", "--robot", address, "--robot-token-file", str(token_file))
    agent = None
    try:
        assert cli("users", "add", "root", "--role", "admin", data_dir=tmp_path / "data", input=PASSWORD + "\n").returncode == 0
        token = cli("tokens", "create", "--user", "root", data_dir=tmp_path / "data").stdout.strip().splitlines()[-1]
        headers = {"Authorization": f"Bearer {token}"}
        keys: set[str] = set()

        def history_keys():
            for point in requests.get(f"{server.url}/api/diagnostics/history", headers=headers, timeout=5).json():
                keys.update(point["values"])
            return keys

        assert wait_for(lambda: "dashboard.cpu" in history_keys(), 10)  # the monitor records, the robot is away
        wait_for(lambda: len(requests.get(f"{server.url}/api/diagnostics/history", headers=headers,
                                          timeout=5).json()) >= 3, 10)
        agent = AgentProcess(tmp_path / "agent", "--listen", address, "--token-file", str(token_file), robot="latebot")
        assert wait_for(lambda: "latebot.latency_ms" in history_keys(), 20), sorted(keys)
        assert not [k for k in keys if "127.0.0.1" in k or k.startswith(("tcp:", "unix:"))], sorted(keys)
    finally:
        if agent is not None:
            agent.stop()
        server.stop()
