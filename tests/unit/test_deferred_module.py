"""ros_memory's stand-in modules on a module of the test's own (no rclpy here): nothing runs
until the first use, the module runs once, and what the import system says stays true."""

import sys

import pytest

from robot_agent.backends import ros_memory


@pytest.fixture
def package(tmp_path, monkeypatch):
    (tmp_path / "deferme").mkdir()
    (tmp_path / "deferme" / "__init__.py").write_text("import sys\nsys.deferme_runs = getattr(sys, 'deferme_runs', 0) + 1\nvalue = 42\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(sys, "deferme_runs", 0, raising=False)
    yield "deferme"
    ros_memory.stop_deferring()
    sys.modules.pop("deferme", None)


def test_nothing_runs_until_the_first_use_and_then_once(package):
    assert ros_memory.defer_imports([package, "no_such_module_here"]) == [package]
    import deferme
    assert type(deferme).__name__ == "DeferredModule" and sys.deferme_runs == 0
    assert deferme.value == 42 and sys.deferme_runs == 1
    assert type(sys.modules[package]).__name__ == "module"  # the real one took its place
    assert deferme.value == 42 and sys.deferme_runs == 1


def test_after_the_window_imports_are_ordinary_and_the_stand_in_still_lends(package):
    ros_memory.defer_imports([package])
    import deferme as bound  # what a module imported during the window holds
    ros_memory.stop_deferring()
    assert package not in sys.modules
    import deferme
    assert type(deferme).__name__ == "module" and sys.deferme_runs == 1
    assert bound.value == 42 and sys.deferme_runs == 1  # the same real module, not a second run


def test_a_blocked_module_stays_blocked(package):
    ros_memory.defer_imports([package])
    import deferme as bound
    sys.modules[package] = None  # someone made it unimportable meanwhile
    with pytest.raises(ImportError):
        bound.value
    assert sys.deferme_runs == 0
