"""Browser helpers: users made with the real CLI, login through the real form."""

from helpers import PASSWORD, cli


def add_user(server, name, role):
    result = cli("users", "add", name, "--role", role, data_dir=server.data_dir, input=PASSWORD + "\n")
    assert result.returncode == 0, result.stderr


def ui_login(page, server, name, password=PASSWORD):
    page.goto(server.url + "/login")
    page.fill('input[name="username"]', name)
    page.fill('input[name="password"]', password)
    page.click('button[type="submit"]')
    page.wait_for_url(server.url + "/")
