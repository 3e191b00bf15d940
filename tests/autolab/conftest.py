"""Fixtures for the Autolab console (see lab_support.py)."""

from __future__ import annotations

from pathlib import Path

import pytest
from lab_support import AIDO_PYTHON, Console, SimLab


@pytest.fixture(scope="module")
def aido_python():
    if not AIDO_PYTHON.exists():
        pytest.fail("the AIDO peers are not installed: run `make test` (it creates .venv-aido)")
    return AIDO_PYTHON


@pytest.fixture(scope="module")
def sim_lab(tmp_path_factory, aido_python):
    lab = SimLab(Path(tmp_path_factory.mktemp("lab")))
    yield lab
    lab.stop()


@pytest.fixture(scope="module")
def console(sim_lab, tmp_path_factory):
    started = Console(Path(tmp_path_factory.mktemp("console")), sim_lab)
    yield started
    started.stop()

