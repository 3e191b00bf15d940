"""Fixtures of the LTI tests: one dashboard and one platform per module (see lti_support.py)."""

from __future__ import annotations

import pytest
from lti_platform import Platform
from lti_support import start_world


@pytest.fixture(scope="module")
def lti_world(tmp_path_factory):
    world = start_world(tmp_path_factory, Platform())
    yield world
    world.server.stop()
    world.platform.stop()


@pytest.fixture
def lti(lti_world):
    lti_world.reset()
    return lti_world
