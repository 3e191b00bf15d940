"""Real Chromium (Debian's /usr/bin/chromium) driven by Playwright; never a downloaded browser."""

import shutil

import pytest

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]


@pytest.fixture(scope="session")
def browser(playwright):
    if not shutil.which("chromium"):
        pytest.fail("chromium is not installed: run `make test` (it installs Debian's chromium as root)")
    b = playwright.chromium.launch(executable_path=CHROMIUM, args=ARGS)
    yield b
    b.close()


class Watched:
    """A page that records console errors and uncaught exceptions."""

    def __init__(self, context):
        self.context = context
        self.page = context.new_page()
        self.errors: list[str] = []
        self.page.on("console", lambda m: self.errors.append(f"console: {m.text}") if m.type == "error" else None)
        self.page.on("pageerror", lambda e: self.errors.append(f"pageerror: {e}"))


@pytest.fixture
def new_page(browser):
    contexts = []

    def _new(**context_options):
        ctx = browser.new_context(**context_options)
        contexts.append(ctx)
        return Watched(ctx)

    yield _new
    for ctx in contexts:
        ctx.close()


@pytest.fixture
def stack(tmp_path):
    """The simulated robot stack as `make run` starts it (see robot_stack.py)."""
    from robot_stack import Stack

    s = Stack(tmp_path / "data")
    yield s
    s.stop()
