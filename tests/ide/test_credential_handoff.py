"""A link to a service may carry a tab's credential once (a course learner has no session): the
proxy keeps it in an HttpOnly cookie of that service's path, redirects without it, never passes
it on; a link from another site is refused."""

from __future__ import annotations

import requests
from helpers import cli


def test_a_credential_in_a_link_becomes_a_cookie_of_the_services_path(gateway):
    gw = gateway()
    dev = gw.session("dev")
    gw.start(dev, "echo")
    made = cli("tokens", "create", "--user", "dev", "--name", "tab", data_dir=gw.server.data_dir)
    token = made.stdout.strip().splitlines()[-1]
    link = f"{gw.url}/ide/echo/file.py?grant={token}&line=3"
    cross = requests.get(link, headers={"Sec-Fetch-Site": "cross-site"}, allow_redirects=False, timeout=10)
    assert cross.status_code == 403 and "Set-Cookie" not in cross.headers
    browser = requests.Session()  # no session of its own: a learner's new window
    opened = browser.get(link, headers={"Sec-Fetch-Site": "same-origin"}, allow_redirects=False, timeout=10)
    assert opened.status_code == 303 and opened.headers["Location"] == "/ide/echo/file.py?line=3"
    cookie = opened.headers["Set-Cookie"]
    assert cookie.startswith(f"rd_embed={token};")
    for part in ("Path=/ide/echo/", "HttpOnly", "Secure", "SameSite=None", "Partitioned"):
        assert part in cookie, part
    # the browser comes back with the cookie (requests would not send a Secure one over http)
    got = requests.get(gw.url + "/ide/echo/file.py?line=3", headers={"Cookie": f"rd_embed={token}"}, timeout=10)
    assert got.status_code == 200, got.text
    echoed = got.json()
    assert echoed["path"] == "/file.py?line=3"
    assert token not in str(echoed["headers"])  # neither the cookie nor the grant reaches the service
    # anywhere else on the dashboard the cookie's path does not reach, and without it nothing works
    assert requests.get(gw.url + "/ide/echo/", timeout=10, headers={"Accept": "application/json"}).status_code == 401
