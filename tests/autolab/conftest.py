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



def _ide_fixtures():
    """The IDE tests' loopback-only Docker engine fixture (tests/ide/conftest.py), reused."""
    import importlib.util
    import sys

    from helpers import ROOT

    sys.path.insert(0, str(ROOT / "tests" / "ide"))  # its own helpers (ide_support)
    spec = importlib.util.spec_from_file_location("ide_conftest", ROOT / "tests" / "ide" / "conftest.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


docker_engine = _ide_fixtures().docker_engine
