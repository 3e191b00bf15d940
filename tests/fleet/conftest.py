"""Fixtures for the fleet tests (fleet_support.py): one stack of twenty robots per module."""

from __future__ import annotations

from pathlib import Path

import pytest
from fleet_support import Fleet


@pytest.fixture(scope="module")
def fleet(tmp_path_factory):
    started = Fleet(Path(tmp_path_factory.mktemp("fleet")))
    yield started
    started.stop()
