"""Socket.IO against the real server: authentication, origins, re-validation at every event."""

import pytest
import requests
import socketio
from helpers import PASSWORD, cli


@pytest.fixture
def server(live_server):
    server = live_server(settings='[packages.core]\nembed_origins = ["http://127.0.0.2:9999"]\n')
    assert cli("users", "add", "op", "--role", "operator", data_dir=server.data_dir, input=PASSWORD + "\n").returncode == 0
    token = cli("tokens", "create", "--user", "op", data_dir=server.data_dir).stdout.strip().splitlines()[-1]
    server.token = token
    return server


def connect(server, namespace="/", transports=("websocket",), **kwargs):
    client = socketio.Client(reconnection=False)
    client.connect(server.url, namespaces=[namespace], transports=list(transports), wait_timeout=5, **kwargs)
    return client


def test_refused_without_credentials(server):
    with pytest.raises(socketio.exceptions.ConnectionError):
        connect(server)
    with pytest.raises(socketio.exceptions.ConnectionError):
        connect(server, auth={"token": "rdt_forged_token"})


def test_token_connects_and_events_answer(server):
    client = connect(server, auth={"token": server.token})
    try:
        ack = client.call("ping", 123, timeout=5)
        assert ack["ok"] is True and ack["echo"] == 123
        assert client.call("whoami", timeout=5)["name"] == "op"
        unknown = client.call("no_such_event", timeout=5)
        assert unknown["error"]["code"] == "unknown_event"
    finally:
        client.disconnect()


def test_origin_must_be_own_or_configured_embed_origin(server):
    # polling: the websocket client adds an Origin header of its own beside ours
    auth, polling = {"token": server.token}, ("polling",)
    with pytest.raises(socketio.exceptions.ConnectionError):
        connect(server, auth=auth, headers={"Origin": "http://evil.example"}, transports=polling)
    with pytest.raises(socketio.exceptions.ConnectionError):
        connect(server, auth=auth, headers={"Origin": "null"}, transports=polling)
    own = connect(server, auth=auth, headers={"Origin": server.url}, transports=polling)
    embed = connect(server, auth=auth, headers={"Origin": "http://127.0.0.2:9999"}, transports=polling)
    assert own.call("ping", timeout=5)["ok"] and embed.call("ping", timeout=5)["ok"]
    own.disconnect()
    embed.disconnect()


def test_session_cookie_socket_loses_access_at_logout(server):
    http = requests.Session()
    page = http.get(server.url + "/login", timeout=5).text
    import re

    csrf = re.search(r'name="csrf_token" value="([^"]+)"', page).group(1)
    resp = http.post(server.url + "/login", data={"username": "op", "password": PASSWORD, "csrf_token": csrf},
                     allow_redirects=False, timeout=5)
    assert resp.status_code == 302
    cookie = "; ".join(f"{c.name}={c.value}" for c in http.cookies)
    client = connect(server, headers={"Cookie": cookie, "Origin": server.url}, transports=("polling",))
    try:
        assert client.call("ping", 1, timeout=5)["ok"] is True
        home = http.get(server.url + "/", timeout=5).text
        csrf = re.search(r'name="csrf-token" content="([^"]+)"', home).group(1)
        http.post(server.url + "/logout", data={"csrf_token": csrf}, timeout=5)
        after = client.call("ping", 2, timeout=5)
        assert after["ok"] is False and after["error"]["code"] == "unauthenticated"
    finally:
        client.disconnect()


def test_revoked_token_loses_access_on_open_socket(server):
    client = connect(server, auth={"token": server.token})
    try:
        assert client.call("ping", timeout=5)["ok"] is True
        token_id = server.token.split("_")[1]
        assert cli("tokens", "revoke", token_id, data_dir=server.data_dir).returncode == 0
        assert client.call("ping", timeout=5)["error"]["code"] == "unauthenticated"
    finally:
        client.disconnect()
