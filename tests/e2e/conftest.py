"""The e2e tests' fixtures; the Chromium ones (`browser`, `new_page`) are in tests/conftest.py."""

import pytest


@pytest.fixture
def stack(tmp_path):
    """The simulated robot stack as `make run` starts it (see robot_stack.py)."""
    from robot_stack import Stack

    s = Stack(tmp_path / "data")
    yield s
    s.stop()
